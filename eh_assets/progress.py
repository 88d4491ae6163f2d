"""What a person sees while an asset runs: a line as it starts and as it ends (elapsed wall time,
CPU time, peak memory), and the progress of its long stages (``eh_core.progress``) as a tqdm bar in
the terminal and as Dagster log events (the UI's run view).

The start / end lines go to the Python logger ``eh_assets.progress`` (``eh annotate`` prints it,
:func:`print_progress_lines`) and to ``context.log``; each end line's record carries the figures
as attributes (``asset``, ``clip``, ``status``, ``wall_s``, ``cpu_s``, ``peak_rss_mb``) for
``benchmarks/pipeline_scale.py``.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import logging
import resource
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

from tqdm import tqdm

from eh_core.progress import reporting

LOGGER = logging.getLogger("eh_assets.progress")
LOG_INTERVAL_S = 10.0  # Dagster log events of a stage's progress: at most one per this, plus its end


class DagsterProgress:
    """An ``eh_core.progress.ProgressReporter``: one tqdm bar per stage on stderr (when stderr is a
    terminal) and a ``context.log.info`` line per stage at most every ``interval_s``, with counts,
    rate and ETA in tqdm's format."""

    def __init__(self, log: Any, label: str, interval_s: float = LOG_INTERVAL_S, file: TextIO | None = None) -> None:
        self.log, self.label, self.interval_s, self.file = log, label, interval_s, file
        self._bars: dict[str, tqdm] = {}
        self._t0: dict[str, float] = {}
        self._last_log: dict[str, float] = {}
        self._state: dict[str, tuple[int, int | None]] = {}  # a disabled bar (no terminal) counts nothing

    def update(self, stage: str, done: int, total: int | None) -> None:
        bar = self._bars.get(stage)
        if bar is None:
            # disable=None: no bar when the stream is not a terminal (CI logs, pipes)
            bar = self._bars[stage] = tqdm(total=total, desc=f"{self.label} {stage}", unit="step", leave=False,
                                           file=self.file or sys.stderr, disable=None, dynamic_ncols=True)
            self._t0[stage] = time.perf_counter()
            self._last_log[stage] = -float("inf")
        if total is not None and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)
        self._state[stage] = (done, total)
        now = time.perf_counter()
        if now - self._last_log[stage] >= self.interval_s or (total is not None and done >= total):
            self._last_log[stage] = now
            self.log.info(self.meter(stage, done, total, now - self._t0[stage]))

    def close(self, stage: str) -> None:
        bar = self._bars.pop(stage, None)
        if bar is not None:
            done, total = self._state.pop(stage, (0, None))
            bar.close()
            if total is None or done < total:  # a stage that reached its total logged its last line already
                self.log.info(self.meter(stage, done, total, time.perf_counter() - self._t0[stage]))

    def meter(self, stage: str, done: int, total: int | None, elapsed: float) -> str:
        return tqdm.format_meter(done, total, elapsed, prefix=f"{self.label} {stage}", unit="step", ncols=0)


def _peak_rss_reset() -> bool:
    """Resets the process's peak resident size (Linux: ``clear_refs`` 5); False where it cannot."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_rss_mb() -> float:
    """Peak resident size since the last reset (VmHWM), else of the whole process (ru_maxrss)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0


@contextlib.contextmanager
def asset_run(context: Any) -> Iterator[None]:
    """Start / end lines of one asset x clip, and its stages' progress (module docstring)."""
    asset = context.asset_key.to_user_string() if context.has_assets_def else context.op_def.name
    clip = context.partition_key if context.has_partition_key else "-"
    label = f"{asset} [{clip}]"
    _peak_rss_reset()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    LOGGER.info("%s started", label, extra={"asset": asset, "clip": clip, "status": "started"})
    context.log.info(f"{label} started")
    status = "failed"
    try:
        with reporting(DagsterProgress(context.log, label)):
            yield
        status = "done"
    finally:
        wall, cpu, rss = time.perf_counter() - wall0, time.process_time() - cpu0, _peak_rss_mb()
        line = f"{label} {status} in {wall:.1f} s (CPU {cpu:.1f} s, peak RSS {rss:.0f} MB)"
        LOGGER.info(line, extra={"asset": asset, "clip": clip, "status": status, "wall_s": wall, "cpu_s": cpu,
                                 "peak_rss_mb": rss})
        context.log.info(line)


def _takes_context(fn: Callable[..., Any]) -> bool:
    """Whether Dagster passes ``fn`` a context: its first parameter is named ``context`` (or
    ``_``) or annotated with a context type, the rule Dagster applies."""
    params = list(inspect.signature(fn).parameters.values())
    if not params:
        return False
    first = params[0]
    return first.name in ("context", "_context", "_") or "Context" in str(first.annotation)


def timed(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` (an asset's compute function, plain or generator) inside :func:`asset_run`; the
    signature Dagster reads is ``fn``'s own (``functools.wraps``)."""

    if not _takes_context(fn):
        return fn  # nothing to log through: an asset without a context gets no start / end lines

    def context_of(args, kwargs):
        return kwargs["context"] if "context" in kwargs else args[0]

    if inspect.isgeneratorfunction(fn):
        @functools.wraps(fn)
        def gen_wrapper(*args, **kwargs):
            with asset_run(context_of(args, kwargs)):
                yield from fn(*args, **kwargs)
        return gen_wrapper

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with asset_run(context_of(args, kwargs)):
            return fn(*args, **kwargs)
    return wrapper


@contextlib.contextmanager
def print_progress_lines(stream: TextIO | None = None) -> Iterator[None]:
    """Prints the start / end lines (``eh_assets.progress`` at INFO) on ``stream`` (stdout) inside
    the block."""
    handler = logging.StreamHandler(stream or sys.stdout)
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
    previous = LOGGER.level
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.INFO)
    try:
        yield
    finally:
        LOGGER.removeHandler(handler)
        LOGGER.setLevel(previous)
        handler.flush()
