"""Every ``eh eval annotation`` key on synthetic clips that no choice was made on: the
distribution (median, 90th percentile on the bad side, worst) against each bar. Used by
``benchmarks/camera_poses.py --clips N`` (the command to run; this module holds the parts).

Clip specs are drawn from their own random stream (seed ``--draw-seed``, 2026 by default): scene
from every scene the simulator has, in turn; simulator seed 1000 + a draw (the sample clips and
every tuning clip used seeds below 100); 4-15 exo cameras; 2-4 wearers. Clips are synthesized once
into ``build/generalization/clips/`` and annotated (every annotation asset, in-process, on a fresh
ephemeral Dagster instance) into ``build/generalization/storage/``; both are reused when present
(``--fresh`` re-annotates).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_WORK = ROOT / "build" / "generalization"

# key -> (op, bar, where the bar comes from). "<=": lower is better; ">=": higher is better.
BARS: dict[str, tuple[str, float, str]] = {
    "camera_rotation_error_deg_median": ("<=", 0.2, "issue 5"),
    "camera_position_error_m_median": ("<=", 0.02, "issue 5"),
    "ego_rotation_error_deg_max": ("<=", 0.5, "issue 5"),
    "ego_position_error_m_max": ("<=", 0.03, "issue 5"),
    "ground_height_error_m": ("<=", 0.03, "camera_poses accuracy_ground_m"),
    "box_iou_mean": (">=", 0.85, "boxes_2d min_gt_iou"),
    "box_id_accuracy": (">=", 0.99, "boxes_2d min_gt_id_accuracy"),
    "mesh_mpjpe_m": ("<=", 0.03, "README"),
    "mesh_pve_m": ("<=", 0.05, "README"),
}
# Keys without a bar whose good side is high (all others: low is good).
HIGHER_IS_BETTER = ("accuracy", "iou", "recall", "precision", "fitted", "pck", "inlier")


@dataclasses.dataclass(frozen=True)
class ClipSpec:
    scene: str
    seed: int
    exo: int
    people: int
    frames: int
    size: str

    @property
    def name(self) -> str:
        return f"{self.scene}_s{self.seed}_exo{self.exo:02d}_p{self.people}_f{self.frames}_{self.size}"


def draw_specs(n: int, frames: int, size: str, draw_seed: int = 2026) -> list[ClipSpec]:
    """``n`` clip specs, the same for the same arguments (module docstring)."""
    from eh_core.synth.people import SCENES

    rng = np.random.default_rng(draw_seed)
    return [ClipSpec(scene=SCENES[i % len(SCENES)], seed=1000 + int(rng.integers(0, 9000)),
                     exo=int(rng.integers(4, 16)), people=int(rng.integers(2, 5)), frames=frames, size=size)
            for i in range(n)]


def ensure_clip(spec: ClipSpec, clips_root: Path) -> Path:
    """The clip's capture folder, synthesized when missing (an interrupted one is redone)."""
    from eh_core.synth import synthesize

    out = clips_root / spec.name
    if not (out / "metadata.json").is_file():
        t0 = time.perf_counter()
        synthesize(out, spec.scene, seed=spec.seed, frames=spec.frames, people=spec.people, exo=spec.exo,
                   size=spec.size)
        print(f"# synthesized {spec.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def annotate(clips_root: Path, names: list[str], storage: Path, fresh: bool = False) -> dict[str, list]:
    """Annotate the clips ``names`` under ``clips_root`` not yet annotated (all of them with
    ``fresh``); partition key -> its outcomes (empty when reused)."""
    import dagster as dg

    from eh_assets.cli.annotate_runner import annotate_clips, find_clips

    clips = find_clips(clips_root, names)
    todo = [k for k in clips if fresh or not (storage / "meshes" / f"{k}.parquet").is_file()]
    outcomes: dict[str, list] = {k: [] for k in clips}
    if todo:
        with dg.DagsterInstance.ephemeral() as instance:
            for key in todo:
                t0 = time.perf_counter()
                outcomes[key] = annotate_clips(instance, clips_root, [key], storage_root=storage, only=("meshes",))
                failed = [o.asset for o in outcomes[key] if o.status in ("failed", "skipped")]
                print(f"# annotated {key} in {time.perf_counter() - t0:.0f} s"
                      + (f"; failed: {', '.join(failed)}" if failed else ""), flush=True)
    return outcomes


def evaluate(clips_root: Path, names: list[str], storage: Path) -> dict[str, dict[str, float]]:
    """Partition key -> every ``eh eval annotation`` key of the stored products of ``names``."""
    from eh_assets.cli.annotate_runner import find_clips
    from eh_assets.defs.io_manager import read_product
    from eh_core.evaluation import evaluate_annotation

    return {key: evaluate_annotation(folder, storage, key, reader=read_product)
            for key, folder in find_clips(clips_root, names).items()}


def within_bar(key: str, value: float) -> bool:
    """Whether ``value`` of a barred key holds its bar (``BARS``)."""
    op, bar, _ = BARS[key]
    return value <= bar if op == "<=" else value >= bar


def _bad_side(key: str) -> str:
    if key in BARS:
        return BARS[key][0]
    return ">=" if any(word in key for word in HIGHER_IS_BETTER) else "<="


def distribution(results: dict[str, dict[str, float]]) -> list[dict]:
    """One row per key: n, median, p90 on the bad side, worst, the bar and whether the worst holds it."""
    keys = sorted({k for r in results.values() for k in r})
    rows = []
    for key in keys:
        values = np.array([r.get(key, math.nan) for r in results.values()], dtype=float)
        finite = values[np.isfinite(values)]
        op = _bad_side(key)
        if finite.size:
            worst = float(finite.min() if op == ">=" else finite.max())
            p90 = float(np.percentile(finite, 10 if op == ">=" else 90))
            median = float(np.median(finite))
        else:
            worst = p90 = median = math.nan
        bar = BARS.get(key)
        holds = "" if bar is None else ("yes" if finite.size == values.size and within_bar(key, worst) else "NO")
        rows.append(dict(key=key, n=int(finite.size), of=int(values.size), median=median, p90=p90, worst=worst,
                         bar="" if bar is None else f"{bar[0]} {bar[1]:g}", holds=holds))
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| key | clips | median | p90 (bad side) | worst | bar | worst within bar |", "|---|---:|---:|---:|---:|---|---|"]
    lines += [f"| {r['key']} | {r['n']}/{r['of']} | {r['median']:.4g} | {r['p90']:.4g} | {r['worst']:.4g} | "
              f"{r['bar']} | {r['holds']} |" for r in rows]
    return "\n".join(lines)


def per_clip_markdown(results: dict[str, dict[str, float]]) -> str:
    """One row per clip, one column per barred key; a value outside its bar in bold (which clip
    misses which bar: the distribution table says only that one does)."""
    keys = [k for k in BARS if any(k in r for r in results.values())]

    def cell(key: str, value: float | None) -> str:
        if value is None or not math.isfinite(value):
            return "-"
        return f"{value:.4g}" if within_bar(key, value) else f"**{value:.4g}**"

    lines = ["| clip | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
    lines += [f"| {clip} | " + " | ".join(cell(k, r.get(k)) for k in keys) + " |" for clip, r in results.items()]
    return "\n".join(lines)


def face_checks(clips_root: Path, names: list[str], storage: Path, warn_sigmas: float = 1.5) -> dict[str, dict]:
    """Partition key -> the gt-free ``camera_poses:wearer_faces_agree`` figures of its stored
    camera poses (``wearer_faces.face_agreement``): how sharp the check is on clips no choice was
    made on, beside the camera errors it stands in for."""
    from eh_assets.cli.annotate_runner import find_clips
    from eh_assets.defs.io_manager import read_product
    from eh_core.calibration.wearer_faces import Skeletons, face_agreement, per_camera
    from eh_core.camera_poses import STATIC_FRAME
    from eh_core.capture.estimates import read_keypoints2d

    out = {}
    for key, folder in find_clips(clips_root, names).items():
        poses = read_product(storage / "camera_poses" / f"{key}.parquet")
        exo = sorted({str(v) for v, f in zip(poses.view, poses.frame) if f == STATIC_FRAME})
        figures = face_agreement(poses, Skeletons.from_keypoints2d(read_keypoints2d(folder), exo))
        cams = per_camera(figures)
        worst = max(cams, key=cams.get) if cams else "-"
        out[key] = {"face_error_median_sigmas": figures["face_error_median_sigmas"],
                    "worst_camera": worst, "worst_sigmas": cams.get(worst, math.nan),
                    "warns": bool(cams) and cams[worst] > warn_sigmas}
    return out


def face_markdown(faces: dict[str, dict], results: dict[str, dict[str, float]]) -> str:
    lines = ["| clip | exo position median (gt) | faces, all cameras | worst camera | its figure | WARN (> 1.5) |",
             "|---|---:|---:|---|---:|---|"]
    for key, f in faces.items():
        lines.append(f"| {key} | {results[key].get('camera_position_error_m_median', math.nan):.4f} | "
                     f"{f['face_error_median_sigmas']:.3f} | {f['worst_camera']} | {f['worst_sigmas']:.3f} | "
                     f"{'yes' if f['warns'] else 'no'} |")
    return "\n".join(lines)


def run(n: int, frames: int, size: str, work: Path, draw_seed: int = 2026, fresh: bool = False) -> dict:
    """Synthesize, annotate and evaluate ``n`` drawn clips; print the per-clip specs, the table and
    the barred keys per clip; write ``work/results.json``. Returns {"specs", "results", "table"}."""
    from eh_assets.environment import runtime_environment

    specs = draw_specs(n, frames, size, draw_seed)
    clips_root = work / "clips" / f"draw{draw_seed}"
    for spec in specs:
        ensure_clip(spec, clips_root)
    names = [s.name for s in specs]  # a larger earlier draw's extra clips stay out
    storage = work / "storage"
    annotate(clips_root, names, storage, fresh)
    results = evaluate(clips_root, names, storage)
    env = runtime_environment()
    print(f"# environment {env['id']}: " + "  ".join(f"{k} {v}" for k, v in env["versions"].items())
          + "  threads " + " ".join(f"{k}={v}" for k, v in env["threads"].items()))
    print("| clip | scene | seed | exo | wearers | frames |\n|---|---|---:|---:|---:|---:|")
    for spec in specs:
        print(f"| {spec.name} | {spec.scene} | {spec.seed} | {spec.exo} | {spec.people} | {spec.frames} |")
    rows = distribution(results)
    print()
    print(markdown(rows))
    print()
    print(per_clip_markdown(results))
    faces = face_checks(clips_root, names, storage)
    print()
    print(face_markdown(faces, results))
    out = {"specs": [dataclasses.asdict(s) for s in specs], "results": results, "table": rows, "environment": env,
           "face_checks": faces}
    (work / "results.json").write_text(json.dumps(out, indent=1, default=str))
    return out
