"""Progress of the long stages (SfM, localization, bundle adjustment, 2D pose, mesh fitting), for
whoever runs them: a small protocol, so eh_core needs neither Dagster nor a terminal library.

A caller (``eh_assets`` binds one to Dagster's ``context.log`` and a tqdm bar) opens
:func:`reporting` around an eh_core call; the stages inside report through :func:`track` (an
iterable) or :func:`counter` (a native loop with a callback, e.g. pycolmap's mapper). With no
reporter open, both cost one context-variable lookup.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterable, Iterator
from typing import Protocol, TypeVar

T = TypeVar("T")


class ProgressReporter(Protocol):
    """Receives a stage's progress: ``update`` at its start (``done`` = 0) and after each step,
    ``close`` once at its end (also when it raised). ``total`` None: unknown."""

    def update(self, stage: str, done: int, total: int | None) -> None: ...

    def close(self, stage: str) -> None: ...


_CURRENT: contextvars.ContextVar[ProgressReporter | None] = contextvars.ContextVar("eh_progress", default=None)


@contextlib.contextmanager
def reporting(reporter: ProgressReporter | None) -> Iterator[None]:
    """Stages inside the block report to ``reporter`` (None: to nobody)."""
    token = _CURRENT.set(reporter)
    try:
        yield
    finally:
        _CURRENT.reset(token)


class Counter:
    """A stage's step counter (:func:`counter`); call it (or ``advance``) once per step."""

    def __init__(self, reporter: ProgressReporter | None, stage: str, total: int | None) -> None:
        self.reporter, self.stage, self.total, self.done = reporter, stage, total, 0

    def advance(self, n: int = 1) -> None:
        self.done += n
        if self.reporter is not None:
            self.reporter.update(self.stage, self.done, self.total)

    def __call__(self) -> None:  # as a no-argument callback (pycolmap's next_image_callback)
        self.advance()


@contextlib.contextmanager
def counter(stage: str, total: int | None = None) -> Iterator[Counter]:
    """A :class:`Counter` reporting ``stage`` to the current reporter inside the block."""
    reporter = _CURRENT.get()
    steps = Counter(reporter, stage, total)
    if reporter is not None:
        reporter.update(stage, 0, total)
    try:
        yield steps
    finally:
        if reporter is not None:
            reporter.close(stage)


def track(items: Iterable[T], stage: str, total: int | None = None) -> Iterator[T]:
    """``items`` unchanged, one step of ``stage`` reported after each (``total``: ``len(items)``
    when it has one)."""
    if _CURRENT.get() is None:
        yield from items
        return
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with counter(stage, total) as steps:
        for item in items:
            yield item
            steps.advance()
