# Two commands a user needs: `make run` (pipeline end to end on data_samples/) and `make test`.
# Both work on a machine with nothing but Python 3.10+ and make.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip
# CPU PyTorch pinned: an unpinned torch pulls a multi-GB CUDA build.
PIN    := -c constraints-cpu.txt
DATA   ?= data_samples

export DAGSTER_HOME ?= $(CURDIR)/.dagster

.PHONY: run test install install-dev clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml constraints-cpu.txt
	$(PIP) install -q $(PIN) torch
	$(PIP) install -q $(PIN) -e .
	touch $@

$(VENV)/.installed-dev: $(VENV)/.installed
	$(PIP) install -q $(PIN) -e '.[dev]'
	touch $@

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

run: install
	$(BIN)/eh annotate $(DATA)

test: install-dev
	$(BIN)/python -m pytest

clean:
	rm -rf .dagster storage
