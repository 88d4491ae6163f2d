"""How every annotation asset's cost grows with frames, exo cameras, people and image size.

    .venv/bin/python benchmarks/pipeline_scale.py                 # every point, smallest first
    .venv/bin/python benchmarks/pipeline_scale.py --axis frames   # one axis
    .venv/bin/python benchmarks/pipeline_scale.py --quick         # tiny clips: the plumbing in a few minutes

One axis at a time around a base clip (tagging, seed 1, 60 frames, 6 exo, 3 people, ``sample``):
frames 60 / 150 / 300 / 600; exo cameras 6 / 10 / 15; people 2 / 3 / 4; size ``sample`` /
``bench``; plus the ``full`` preset (the release's image sizes) on a 10-frame clip beside its
``sample`` twin, to cost the image-bound stages (there also ``boxes_2d`` and ``poses_2d`` with the
shipped BlazePose); plus ``--axis goal``, issue 15's clip (600 frames, 15 exo, 4 people, ``bench``)
measured whole against its bars (10 minutes of wall time, 8 GB). Clips are synthesized once (``eh synth``) into ``build/pipeline_scale/clips/``;
each point is annotated (every annotation asset, through ``meshes``) in a fresh process on a fresh
ephemeral Dagster instance, and its figures are cached in ``build/pipeline_scale/results/`` (``--fresh``
redoes them). Per asset: wall time, CPU time (the process's, so the figure that does not depend on
what else runs on the shared machine) and peak resident memory, from ``eh_assets.progress``'s end
lines. Per axis, each asset's growth exponent b of ``t ~ x^b`` (least squares on log-log, CPU time).

Prints the tables and writes ``docs/performance.md`` (tables, exponents, plots under
``docs/performance/``) unless ``--no-docs``. A point that does not finish within ``--timeout``
minutes is reported as not measured.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_WORK = ROOT / "build" / "pipeline_scale"
ASSETS = ("clip_manifest", "camera_poses", "cylinders", "boxes_2d", "poses_2d", "poses_3d", "poses_3d_refined",
          "meshes")


@dataclasses.dataclass(frozen=True)
class Point:
    """One clip of the sweep."""

    frames: int = 60
    exo: int = 6
    people: int = 3
    size: str = "sample"
    scene: str = "tagging"
    seed: int = 1

    @property
    def name(self) -> str:
        return f"{self.scene}_s{self.seed}_f{self.frames}_exo{self.exo:02d}_p{self.people}_{self.size}"

    def cost(self) -> float:
        """A rough order: pixels x frames (smaller points run first)."""
        pixels = {"tiny": 0.03, "sample": 0.25, "bench": 0.7, "full": 9.0}.get(self.size, 1.0)
        return self.frames * (self.exo + self.people) * pixels


BASE = Point()
# The release sequence extrapolated to (docs/performance.md): 3 minutes at 20 fps, 15 exo, 4 people, full size.
RELEASE = Point(frames=3600, exo=15, people=4, size="full")
# issue 15's goal: 30 s at 20 fps, 15 exo, 4 people, bench size, under 10 minutes on 2 cores, under 8 GB
GOAL = Point(frames=600, exo=15, people=4, size="bench")
GOAL_WALL_S, GOAL_PEAK_MB = 600.0, 8192.0
AXES: dict[str, list[Point]] = {
    "frames": [dataclasses.replace(BASE, frames=t) for t in (60, 150, 300, 600)],
    "exo": [dataclasses.replace(BASE, exo=e) for e in (6, 10, 15)],
    "people": [dataclasses.replace(BASE, people=p) for p in (2, 3, 4)],
    "size": [dataclasses.replace(BASE, size=s) for s in ("sample", "bench")],
    "full": [dataclasses.replace(BASE, frames=10, people=2, size="full"), dataclasses.replace(BASE, frames=10, people=2)],
    # the full point's sample twin and the 2-person point: frames 10 -> 60 at 2 people
    "frames_p2": [dataclasses.replace(BASE, frames=t, people=2) for t in (10, 60)],
    "goal": [GOAL],  # measured whole: the verdict against GOAL_WALL_S and GOAL_PEAK_MB
}
# the smallest clips SfM still solves (``tiny`` images give it too few matches)
QUICK_BASE = Point(frames=12, exo=4, people=2, size="sample")
QUICK_AXES: dict[str, list[Point]] = {
    "frames": [dataclasses.replace(QUICK_BASE, frames=t) for t in (12, 24)],
    "exo": [dataclasses.replace(QUICK_BASE, exo=e) for e in (4, 6)],
}
AXIS_VALUE = {"frames": "frames", "exo": "exo", "people": "people", "size": "size", "full": "size",
              "frames_p2": "frames", "goal": "size"}
GROWTH = ("frames", "exo", "people")  # the axes with a growth exponent


# ------------------------------------------------------------------------------------ one point
def ensure_clip(point: Point, clips_root: Path) -> tuple[Path, float]:
    """The point's capture folder (synthesized when missing) and the seconds it took (0: cached)."""
    from eh_core.synth import synthesize

    out = clips_root / point.name
    if (out / "metadata.json").is_file():
        return out, 0.0
    t0 = time.perf_counter()
    synthesize(out, point.scene, seed=point.seed, frames=point.frames, people=point.people, exo=point.exo,
               size=point.size)
    return out, time.perf_counter() - t0


class _EndLines(logging.Handler):
    """Collects ``eh_assets.progress``'s end records (asset, status, wall_s, cpu_s, peak_rss_mb)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.rows: list[dict] = []

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(record, "status", "") in ("done", "failed"):
            self.rows.append({k: getattr(record, k) for k in ("asset", "clip", "status", "wall_s", "cpu_s",
                                                                "peak_rss_mb")})


def _annotate(clips_root: Path, key: str, storage: Path, **options) -> tuple[list, list[dict]]:
    """``annotate_clips`` of one clip on a fresh ephemeral instance, in this process: (its outcomes,
    the end-line figures of every asset it ran). ``options``: ``annotate_clips``' keywords."""
    import dagster as dg

    from eh_assets.cli.annotate_runner import annotate_clips
    from eh_assets.progress import LOGGER

    handler = _EndLines()
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.INFO)
    try:
        with dg.DagsterInstance.ephemeral() as instance:
            outcomes = annotate_clips(instance, clips_root, [key], storage_root=storage, **options)
    finally:
        LOGGER.removeHandler(handler)
    return outcomes, handler.rows


def measure(point: Point, work: Path, only: tuple[str, ...] = ("meshes",)) -> dict:
    """Synthesizes (or reuses) the clip and annotates it in this process on a fresh ephemeral
    instance and storage; per-asset figures and the whole run's."""
    import shutil

    from eh_assets.cli.annotate_runner import find_clips

    clips_root = work / "clips"
    clip_dir, synth_s = ensure_clip(point, clips_root)
    storage = work / "storage" / point.name
    shutil.rmtree(storage, ignore_errors=True)
    key = next(iter(find_clips(clips_root, [point.name])))
    wall0, cpu0 = time.perf_counter(), time.process_time()
    outcomes, rows = _annotate(clips_root, key, storage, only=only)
    failed = [f"{o.asset}: {o.error}" for o in outcomes if o.status == "failed" and ":" not in o.asset]
    result = {"point": dataclasses.asdict(point), "name": point.name, "synth_s": synth_s,
              "wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0,
              "assets": {r["asset"]: r for r in rows}, "failed": failed, "clip_dir": str(clip_dir)}
    if point in AXES["full"] and not failed:
        result["shipped"] = measure_shipped(clips_root, key, storage)
    return result


def measure_shipped(clips_root: Path, key: str, storage: Path) -> dict:
    """``boxes_2d`` and ``poses_2d`` again with the shipped estimators (BlazePose: ``eh annotate
    --estimators blazepose --reuse``), the upstream products copied from ``storage``: what detection
    and 2D pose cost per image at the point's image size. {asset: end-line figures, plus
    ``images``: the views x frames it read}."""
    from eh_core.capture.groundtruth import read_product_file
    from eh_core.capture.manifest import ClipManifest

    _, rows = _annotate(clips_root, key, storage / "shipped", only=("poses_2d",), estimators="blazepose",
                        reuse_root=storage)
    manifest = read_product_file(storage / "clip_manifest" / f"{key}.parquet", ClipManifest)
    images = len(manifest.frames) * sum(1 for s in manifest.stream if s in ("", "rgb"))  # exo + ego RGB views
    return {r["asset"]: {**r, "images": images} for r in rows if r["asset"] in ("boxes_2d", "poses_2d")}


def run_point(point: Point, work: Path, fresh: bool, timeout_min: float, only: tuple[str, ...]) -> dict | None:
    """The point's figures: cached, or measured in a child process (its own peak memory); None
    when it did not finish within ``timeout_min``."""
    path = work / "results" / f"{point.name}.json"
    if path.is_file() and not fresh:
        return json.loads(path.read_text())
    path.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, __file__, "--one", json.dumps(dataclasses.asdict(point)), "--work", str(work),
           "--only", *only]
    t0 = time.perf_counter()
    print(f"# {point.name}: running", flush=True)
    try:
        subprocess.run(cmd, check=True, timeout=timeout_min * 60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    except subprocess.TimeoutExpired:
        print(f"# {point.name}: not finished in {timeout_min:g} min: not measured", flush=True)
        return None
    except subprocess.CalledProcessError as exc:
        print(f"# {point.name}: failed ({exc.returncode})", flush=True)
        return None
    print(f"# {point.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    return json.loads(path.read_text())


# ------------------------------------------------------------------------------------ analysis
def exponent(xs, ys) -> float:
    """b of y ~ x^b by least squares on log-log (NaN with fewer than 2 usable points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y and y > 0]
    if len(pts) < 2 or len({p[0] for p in pts}) < 2:
        return float("nan")
    a = np.array(pts)
    return float(np.polyfit(a[:, 0], a[:, 1], 1)[0])


def axis_table(axis: str, results: dict[str, dict], points: list[Point], key: str = "cpu_s") -> dict:
    """Per asset: the value of ``key`` at each measured point of ``axis`` and the exponent."""
    measured = [p for p in points if p.name in results]
    xs = [getattr(p, AXIS_VALUE[axis]) for p in measured]
    rows = {}
    for asset in [*ASSETS, "total"]:
        ys = [(_total(results[p.name], key) if asset == "total" else
               results[p.name]["assets"].get(asset, {}).get(key)) for p in measured]
        rows[asset] = {"values": ys, "exponent": exponent(xs, ys) if AXIS_VALUE[axis] in GROWTH else float("nan")}
    return {"xs": xs, "rows": rows}


def _total(result: dict, key: str) -> float:
    return float(sum(a.get(key, 0.0) for a in result["assets"].values())) if key != "peak_rss_mb" else float(
        max((a.get(key, 0.0) for a in result["assets"].values()), default=0.0))


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "-" if math.isnan(v) else (f"{v:.2f}" if abs(v) < 10 else f"{v:.0f}")
    return str(v)


def markdown(axis: str, results: dict[str, dict], points: list[Point]) -> str:
    measured = [p for p in points if p.name in results]
    if not measured:
        return f"Axis `{axis}`: no point measured.\n"
    cpu, wall, rss = (axis_table(axis, results, points, k) for k in ("cpu_s", "wall_s", "peak_rss_mb"))
    xs = cpu["xs"]
    grow = AXIS_VALUE[axis] in GROWTH
    head = ["asset", *[f"CPU s @{x}" for x in xs], *(["b (CPU)"] if grow else []), *[f"wall s @{x}" for x in xs],
            *(["b (wall)"] if grow else []), f"peak MB @{xs[-1]}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for asset in [*ASSETS, "total"]:
        c, w, r = cpu["rows"][asset], wall["rows"][asset], rss["rows"][asset]
        cells = [asset, *map(_fmt, c["values"]), *([_fmt(c["exponent"])] if grow else []),
                 *map(_fmt, w["values"]), *([_fmt(w["exponent"])] if grow else []), _fmt(r["values"][-1])]
        lines.append("| " + " | ".join(cells) + " |")
    missing = [p.name for p in points if p.name not in results]
    if missing:
        lines.append(f"\nNot measured (did not finish or not run): {', '.join(missing)}.")
    return "\n".join(lines) + "\n"


def plot(axis: str, results: dict[str, dict], points: list[Point], out: Path) -> Path | None:
    """CPU time per asset against the axis, log-log; None when fewer than 2 points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = axis_table(axis, results, points, "cpu_s")
    if len(table["xs"]) < 2:
        return None
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    for asset in [*ASSETS, "total"]:
        ys = table["rows"][asset]["values"]
        pts = [(x, y) for x, y in zip(table["xs"], ys) if y]
        if len(pts) >= 2:
            b = table["rows"][asset]["exponent"]
            ax.plot(*zip(*pts), marker="o", lw=2.5 if asset == "total" else 1.2,
                    label=f"{asset} (b={b:.2f})" if not math.isnan(b) else asset)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel({"frames": "frames", "exo": "exo cameras", "people": "people"}[AXIS_VALUE[axis]])
    ax.set_ylabel("CPU seconds")
    ax.set_xticks(table["xs"], [str(x) for x in table["xs"]])
    ax.set_title(f"CPU time per asset against {axis} (log-log)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    ax.grid(True, which="both", alpha=0.3)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def report(results: dict[str, dict], axes: dict[str, list[Point]], docs: Path | None, command: str) -> str:
    """The tables (printed) and, with ``docs``, the generated part of docs/performance.md + plots."""
    parts = []
    for axis, points in axes.items():
        parts.append(f"### Axis `{axis}`\n\n" + markdown(axis, results, points))
    if "full" in axes:
        parts.append(shipped_table(results))
    if "goal" in axes:
        parts.append(goal_verdict(results.get(GOAL.name)))
    for target in (GOAL, RELEASE):
        parts.append(f"### Extrapolated: {target.frames} frames, {target.exo} exo, {target.people} people, "
                     f"`{target.size}` size (EXTRAPOLATION, not measured)\n\n" + extrapolate(results, axes, target))
    text = "\n".join(parts)
    if docs is not None:
        images = []
        for axis in axes:
            if AXIS_VALUE[axis] in GROWTH:
                png = plot(axis, results, axes[axis], docs.parent / "performance" / f"cpu_vs_{axis}.png")
                if png is not None:
                    images.append(f"![CPU time per asset against {axis}](performance/{png.name})")
        generated = (f"<!-- generated by `{command}` -->\n\n" + text + "\n" + "\n\n".join(images) + "\n")
        write_generated(docs, generated)
    return text


# assets that read no per-camera data (3D tracks only): their cost does not grow with cameras
NO_CAMERA_INPUT = ("clip_manifest", "cylinders", "poses_3d_refined", "meshes")


def shipped_table(results: dict[str, dict]) -> str:
    """Markdown: detection and 2D pose with the shipped BlazePose at the ``full`` axis' sizes."""
    lines = ["#### The `full` points with the shipped estimators (BlazePose, `--estimators blazepose`)\n",
             "| clip | asset | images | CPU s | wall s | CPU ms / image | peak MB |", "|---|---|---|---|---|---|---|"]
    for point in AXES["full"]:
        for asset, r in results.get(point.name, {}).get("shipped", {}).items():
            lines.append(f"| {point.name} | {asset} | {r['images']} | {_fmt(r['cpu_s'])} | {_fmt(r['wall_s'])} | "
                         f"{1000 * r['cpu_s'] / max(r['images'], 1):.0f} | {r['peak_rss_mb']:.0f} |")
    return "\n".join(lines) + "\n" if len(lines) > 3 else ""


def goal_verdict(result: dict | None) -> str:
    """The goal clip's whole run (every annotation asset, Dagster included) against the issue's bars."""
    if result is None:
        return f"**Goal ({GOAL.name})**: not measured.\n"
    wall, cpu = result["wall_s"], result["cpu_s"]
    peak = _total(result, "peak_rss_mb")
    ok = wall < GOAL_WALL_S and peak < GOAL_PEAK_MB and not result["failed"]
    return (f"**Goal ({GOAL.name}, measured)**: the whole run {wall / 60:.1f} min wall (bar "
            f"{GOAL_WALL_S / 60:.0f}), {cpu / 60:.1f} min CPU, peak resident memory {peak / 1024:.2f} GB (bar "
            f"{GOAL_PEAK_MB / 1024:.0f}); failed assets: {len(result['failed'])}: "
            f"**{'met' if ok else 'not met'}**.\n")


def extrapolate(results: dict[str, dict], axes: dict[str, list[Point]], target: Point = RELEASE) -> str:
    """A Markdown table: each asset's CPU time at ``target``, extrapolated from the base point by the
    measured exponents (t = t_base * (x / x_base)^b per axis; an axis with no exponent: b = 1,
    marked) and, for the image size, the measured ratio full / sample (or bench / sample times the
    pixel ratio, marked) at the base clip's counts. Every figure of it is an extrapolation."""
    if BASE.name not in results:
        return "No extrapolation: the base point was not measured.\n"
    full = next((p for p in AXES["full"] if p.size == "full" and p.name in results), None)
    small = dataclasses.replace(full, size="sample") if full is not None else None
    bench = dataclasses.replace(BASE, size="bench")
    rows, total, total_linear, notes = [], 0.0, 0.0, set()
    for asset in ASSETS:
        t = results[BASE.name]["assets"].get(asset, {}).get("cpu_s")
        if not t:
            continue
        factors = []
        for axis in GROWTH:
            b = axis_table(axis, results, AXES[axis])["rows"][asset]["exponent"]
            if math.isnan(b) and axis == "frames":  # frames 10 -> 60 at 2 people where 150+ is missing
                b = axis_table("frames_p2", results, AXES["frames_p2"])["rows"][asset]["exponent"]
                if not math.isnan(b):
                    notes.add("(‡) frames exponent from 10 -> 60 frames at 2 people (the 150-600 frame points "
                              "were not measured)")
                    factors.append(((getattr(target, axis) / getattr(BASE, axis)) ** b, f"{b:.2f}‡"))
                    continue
            if not math.isnan(b) and b < 0:  # more of something cannot make a stage cheaper: clip variation
                notes.add("(§) measured exponent below 0 (clip-to-clip variation): 0 used")
                factors.append((1.0, f"{b:.2f}§"))
                continue
            if math.isnan(b) and axis == "exo" and asset in NO_CAMERA_INPUT:
                notes.add("(0) no per-camera input by construction: 0 assumed")
                factors.append((1.0, "0 (0)"))
                continue
            if math.isnan(b):
                b, mark = 1.0, "*"
                notes.add("(*) exponent not measured on this axis: 1 assumed")
            else:
                mark = ""
            factors.append((getattr(target, axis) / getattr(BASE, axis)) ** b)
            factors[-1] = (factors[-1], f"{b:.2f}{mark}")
        size_factor, size_note = _size_factor(results, asset, target.size, full, small, bench, t)
        if "†" in size_note:
            notes.add("† full-size factor not measured: bench/sample ratio scaled by the exo pixel count")
        est = t * size_factor
        for f, _ in factors:
            est *= f
        # the same with growth linear in frames and cameras (b = 1): the bound for per-frame and
        # per-camera work once the fixed costs that dominate these small clips are paid
        linear = t * size_factor * (target.frames / BASE.frames) * factors[1][0] * factors[2][0]
        if factors[1][1].endswith("‡") is False and "*" not in factors[1][1] and asset not in NO_CAMERA_INPUT:
            linear = linear / factors[1][0] * (target.exo / BASE.exo)
        total += est
        total_linear += linear
        rows.append(f"| {asset} | {t:.1f} | " + " | ".join(b for _, b in factors)
                    + f" | {size_note} | {est / 60:.1f} | {linear / 60:.1f} |")
    head = ("| asset | CPU s at base | b frames | b exo | b people | size factor | CPU min, measured b "
            "| CPU min, linear in frames and exo |\n|---|---|---|---|---|---|---|---|\n")
    text = head + "\n".join(rows) + f"\n| **total** | | | | | | **{total / 60:.0f}** | **{total_linear / 60:.0f}** |\n"
    return text + ("\n" + "; ".join(sorted(notes)) + "\n" if notes else "")


def _size_factor(results, asset, size, full, small, bench, t_base) -> tuple[float, str]:
    """CPU time at ``size`` over CPU time at ``sample`` for ``asset``, measured where possible."""
    if size == "sample":
        return 1.0, "1"
    if size == "bench" and bench.name in results:
        a = results[bench.name]["assets"].get(asset, {}).get("cpu_s")
        return (a / t_base, f"{a / t_base:.2f} (bench/sample, measured)") if a else (1.0, "1 (not measured)")
    if size == "full" and full is not None and small is not None and small.name in results:
        a = results[full.name]["assets"].get(asset, {}).get("cpu_s")
        c = results[small.name]["assets"].get(asset, {}).get("cpu_s")
        if a and c:
            return a / c, f"{a / c:.1f} (full/sample at {full.frames} frames, measured)"
    if size == "full" and bench.name in results:
        a = results[bench.name]["assets"].get(asset, {}).get("cpu_s")
        if a:
            px = (3840 * 2160) / (960 * 540)
            return a / t_base * px, f"{a / t_base * px:.1f} (bench/sample x {px:.0f}; †)"
    return 1.0, "1 (not measured)"


BEGIN, END = "<!-- pipeline_scale: begin -->", "<!-- pipeline_scale: end -->"


def write_generated(docs: Path, generated: str) -> None:
    """Replaces the text between the markers of ``docs`` (created with them when missing), atomically."""
    old = docs.read_text() if docs.is_file() else f"# Performance\n\n{BEGIN}\n{END}\n"
    if BEGIN not in old:
        old += f"\n{BEGIN}\n{END}\n"
    head, rest = old.split(BEGIN, 1)
    tail = rest.split(END, 1)[1] if END in rest else ""
    tmp = docs.with_name(f".{docs.name}.tmp")
    docs.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_text(f"{head}{BEGIN}\n{generated}{END}{tail}")
    tmp.replace(docs)


# ------------------------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--axis", action="append", choices=sorted(AXES), help="only these axes (repeatable)")
    ap.add_argument("--quick", action="store_true", help="small clips (12-24 frames, 4-6 exo, 2 people, sample size): the plumbing")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--fresh", action="store_true", help="re-measure cached points")
    ap.add_argument("--timeout", type=float, default=60.0, help="minutes per point (default 60)")
    ap.add_argument("--max-cost", type=float, default=float("inf"), help="skip points costlier than this (Point.cost)")
    ap.add_argument("--cached", action="store_true", help="run nothing: report the points already measured")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--only", nargs="+", default=["meshes"], help=argparse.SUPPRESS)
    ap.add_argument("--one", help=argparse.SUPPRESS)  # the child process of one point
    args = ap.parse_args(argv)
    if args.one:
        point = Point(**json.loads(args.one))
        result = measure(point, args.work, tuple(args.only))
        out = args.work / "results" / f"{point.name}.json"
        tmp = out.with_name(f".{out.name}.tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(out)
        return 0
    axes = QUICK_AXES if args.quick else {a: p for a, p in AXES.items() if not args.axis or a in args.axis}
    work = args.work / "quick" if args.quick else args.work
    todo = sorted({p for pts in axes.values() for p in pts}, key=Point.cost)
    results = {}
    for point in todo:
        if point.cost() > args.max_cost:
            print(f"# {point.name}: skipped (cost {point.cost():.0f} > --max-cost)", flush=True)
            continue
        cached = work / "results" / f"{point.name}.json"
        if args.cached:
            r = json.loads(cached.read_text()) if cached.is_file() else None
        else:
            r = run_point(point, work, args.fresh, args.timeout, tuple(args.only))
        if r is not None:
            results[point.name] = r
    command = "benchmarks/pipeline_scale.py" + (" --quick" if args.quick else "") + "".join(
        f" --axis {a}" for a in (args.axis or [])) + (" --cached" if args.cached else "")
    print(report(results, axes, None if args.no_docs or args.quick else args.docs, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
