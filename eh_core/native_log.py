"""The log lines native code (pycolmap, COLMAP, Ceres through glog) writes to file descriptor 2,
routed through Python logging and counted.

Ceres's Levenberg-Marquardt prints "Linear solver failure. Failed to compute a step: Eigen
failure. Unable to perform dense Cholesky factorization." each time it rejects a step and retries
with more damping (pycolmap's absolute-pose refinement and bundle adjustments): not an error, but
a fresh ``make run`` printed 192 of them. glog writes straight to fd 2, past ``sys.stderr``, so
the only way to route them is to point fd 2 at a temporary file around the native call
(:func:`capture_native_log`), then parse the file and forward each line to the logger
``eh_core.native``:

- Ceres solver lines (step rejections, :data:`CERES_SOLVER_FILES`) at the level named by
  ``$EH_CERES_LOG_LEVEL`` (``DEBUG``, ``INFO``, ``WARNING``, ``ERROR``; default ``DEBUG``: quiet
  unless a handler asks for debug),
- every other glog line at its own severity (I -> INFO, W -> WARNING, E / F -> ERROR),
- anything else written to fd 2 meanwhile (not glog) at WARNING, unchanged.

Every line is also counted in each :class:`NativeLogTally` opened by :func:`counting` around the
call (contextvars: a Dagster asset opens one and puts the counts in its metadata).
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import dataclasses
import logging
import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterator

LOGGER = logging.getLogger("eh_core.native")
ENV_CERES_LEVEL = "EH_CERES_LOG_LEVEL"
DEFAULT_CERES_LEVEL = logging.DEBUG
# Ceres minimizer sources whose warnings are step rejections the solver recovers from.
CERES_SOLVER_FILES = ("levenberg_marquardt_strategy.cc", "dogleg_strategy.cc", "trust_region_minimizer.cc",
                      "trust_region_strategy.cc", "line_search_minimizer.cc")
# glog's prefix: severity, yyyymmdd, time, thread id, file:line]
# (pycolmap.logging's own lines read file:function:line]).
_GLOG = re.compile(r"^([IWEF])(\d{8}) (\d\d:\d\d:\d\d\.\d+)\s+(\d+) ([^\]\s]+):(\d+)\] ?(.*)$")
_SEVERITY = {"I": logging.INFO, "W": logging.WARNING, "E": logging.ERROR, "F": logging.CRITICAL}


@dataclasses.dataclass
class NativeLogTally:
    """Counts of the native log lines seen while it was open (:func:`counting`)."""

    lines: int = 0
    ceres_solver_warnings: int = 0
    """Ceres step rejections ("Linear solver failure ... Cholesky"): recovered, not errors."""
    warnings: int = 0
    """other glog WARNING lines"""
    errors: int = 0
    """glog ERROR / FATAL lines"""
    other: int = 0
    """lines on fd 2 that are not glog's"""

    def as_metadata(self) -> dict[str, int]:
        return {"ceres_solver_warnings": self.ceres_solver_warnings, "native_log_warnings": self.warnings,
                "native_log_errors": self.errors}


_TALLIES: contextvars.ContextVar[tuple[NativeLogTally, ...]] = contextvars.ContextVar("eh_native_tallies", default=())
_LOCK = threading.Lock()  # fd 2 is process-wide: one capture at a time
_DEPTH = threading.local()


@contextlib.contextmanager
def counting() -> Iterator[NativeLogTally]:
    """A :class:`NativeLogTally` that counts every line captured inside the block (nested ones too)."""
    tally = NativeLogTally()
    token = _TALLIES.set((*_TALLIES.get(), tally))
    try:
        yield tally
    finally:
        _TALLIES.reset(token)


def ceres_level() -> int:
    """The level of Ceres's solver lines: ``$EH_CERES_LOG_LEVEL`` (a logging level name), else DEBUG.
    Raises ValueError naming the variable for an unknown name."""
    name = os.environ.get(ENV_CERES_LEVEL, "").strip().upper()
    if not name:
        return DEFAULT_CERES_LEVEL
    level = logging.getLevelName(name)
    if not isinstance(level, int):
        raise ValueError(f"${ENV_CERES_LEVEL}={name!r}: not a logging level (DEBUG, INFO, WARNING, ERROR)")
    return level


def _flush_c_stdio() -> None:
    """fflush(NULL): whatever native code buffered in C stdio lands in the file before fd 2 is restored."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no libc symbols (not Linux / macOS): glog flushes stderr itself
        pass


@contextlib.contextmanager
def capture_native_log() -> Iterator[None]:
    """Points fd 2 at a temporary file inside the block, then forwards its lines (module docstring).

    Re-entrant (an inner capture is part of the outer one). Python's own ``sys.stderr`` writes in
    the block are captured too and come out after it, as WARNING lines.
    """
    if getattr(_DEPTH, "n", 0):
        yield
        return
    level = ceres_level()  # a bad $EH_CERES_LOG_LEVEL fails before anything is redirected
    with _LOCK, tempfile.TemporaryFile() as sink:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(sink.fileno(), 2)
        _DEPTH.n = 1
        try:
            yield
        finally:
            _DEPTH.n = 0
            try:
                sys.stderr.flush()
            except ValueError:  # closed by the caller
                pass
            _flush_c_stdio()
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            forward(sink.read().decode("utf-8", errors="replace"), level)


def _records(text: str) -> Iterator[str]:
    """Lines of ``text`` grouped into records: a glog line with the lines that follow it up to the
    next glog line (Ceres writes multi-line warnings); lines before any glog line one each."""
    record: list[str] = []
    for line in text.splitlines():
        if _GLOG.match(line) or not record or not _GLOG.match(record[0]):
            if record and "".join(record).strip():
                yield "\n".join(record).rstrip()
            record = [line]
        else:
            record.append(line)
    if record and "".join(record).strip():
        yield "\n".join(record).rstrip()


def forward(text: str, ceres: int | None = None) -> NativeLogTally:
    """Logs each line of ``text`` (native output) on :data:`LOGGER` and counts it in the open
    tallies; returns the counts of ``text`` alone. ``ceres``: the level of Ceres solver lines
    (default :func:`ceres_level`)."""
    ceres = ceres_level() if ceres is None else ceres
    counts = NativeLogTally()
    for record in _records(text):
        counts.lines += 1
        first, _, rest = record.partition("\n")
        match = _GLOG.match(first)
        if match is None:
            counts.other += 1
            LOGGER.warning("%s", record)
            continue
        severity, source, message = match.group(1), match.group(5), match.group(7)
        if rest:  # the continuation lines of a multi-line message
            message = f"{message}\n{rest}"
        if severity == "W" and source.split(":")[0].rsplit("/", 1)[-1] in CERES_SOLVER_FILES:
            counts.ceres_solver_warnings += 1
            LOGGER.log(ceres, "ceres %s: %s", source, message)
        else:
            if severity == "W":
                counts.warnings += 1
            elif severity in "EF":
                counts.errors += 1
            LOGGER.log(_SEVERITY[severity], "%s: %s", source, message)
    for tally in _TALLIES.get():
        for field in dataclasses.fields(NativeLogTally):
            setattr(tally, field.name, getattr(tally, field.name) + getattr(counts, field.name))
    return counts
