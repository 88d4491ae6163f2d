"""The structure of the paper's Table 2 on synthetic clips with ground truth: 3D pose error (cm)
with 4, 8 and 12 exo cameras (all losses of eq. 1), with 12 cameras each loss ablated in turn, and
the noise-aware triangulation (``TriangulationSettings`` defaults) without the left/right swap fix
and against the method before it ("before": the official pixel residuals, no swap fix, eq. 1 with
temporal weight 1 and no precision weights; docs/poses-3d.md, "Noise-aware triangulation").

    .venv/bin/python benchmarks/annotation_accuracy.py [--root /tmp/eh_table2] [--clips tagging:1 fencing:2]
        [--frames 60]

Clips are generated on demand with ``eh_core.synth.synthesize(..., exo=12, size="sample")`` into
``--root`` (a few minutes each; reused when present; never committed). Pipeline per clip: gt
camera poses (the oracle), cylinders, boxes_2d (simulated detector), poses_2d (simulated
estimator, official cleaning), RANSAC triangulation from an evenly spaced subset of the exo
ring, eq. 1 refinement. Error: MPJPE over the joints triangulation found valid (the refined
figure on the same joints), mean over clips weighted by joints. Prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from eh_core.boxes import propose_boxes, refine_boxes
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.cylinders import compute_cylinders
from eh_core.detection import SimulatedDetector
from eh_core.evaluation.poses import joint_errors_m
from eh_core.pose2d import SimulatedPoseEstimator
from eh_core.pose_refinement import RefinementWeights
from eh_core.poses import TriangulationSettings, estimate_poses_2d, refine_poses, triangulate_poses

ABLATIONS = ("limb", "symmetry", "temporal")  # regularisation (the data term) cannot be removed


def ensure_clip(root: Path, scene: str, seed: int, frames: int) -> Path:
    from eh_core.synth import synthesize

    out = root / f"{scene}_s{seed:02d}_exo12"
    if not (out / "metadata.json").is_file():
        t0 = time.perf_counter()
        synthesize(out, scene, seed=seed, frames=frames, exo=12, size="sample")
        print(f"# synthesized {out} in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def poses2d_of(clip: Path):
    manifest = read_manifest(clip)
    cameras = camera_poses_from_ground_truth(clip)
    cyl = compute_cylinders(cameras, {str(k): int(v) for k, v in manifest.wearers.items()})
    proposals = propose_boxes(cyl, cameras, manifest)
    boxes = refine_boxes(proposals, SimulatedDetector().detect(manifest, views=sorted(set(proposals.view.tolist()))))
    return manifest, cameras, estimate_poses_2d(manifest, boxes, SimulatedPoseEstimator())


@dataclasses.dataclass(frozen=True)
class Config:
    """One table row: exo cameras, eq. 1 weights, triangulation overrides, refinement weighting."""

    label: str
    cameras: int
    weights: RefinementWeights = RefinementWeights()
    triangulation: tuple[tuple[str, object], ...] = ()
    weigh_by_uncertainty: bool = True


# The official code's triangulation: residuals in pixels, every 2D pose as the estimator gave it.
OFFICIAL = (("weigh_by_box_scale", False), ("fix_left_right_swaps", False))


def errors(clip, manifest, cameras, p2, config: Config):
    """(triangulated errors, refined errors) over the valid joints (metres), 2D poses mirrored."""
    exo = manifest.exo_cameras
    pick = [exo[i] for i in np.round(np.linspace(0, len(exo), config.cameras, endpoint=False)).astype(int)]
    settings = TriangulationSettings(exo_views=tuple(pick), **dict(config.triangulation))
    p3 = triangulate_poses(p2, cameras, manifest, settings)
    tri = joint_errors_m(np.where(p3.valid[..., None], p3.joints, np.nan), p3.person, p3.frame, clip)
    refined = refine_poses(p3, config.weights, fps=manifest.fps, weigh_by_uncertainty=config.weigh_by_uncertainty)
    ref = joint_errors_m(refined.joints, refined.person, refined.frame, clip)
    ref = np.where(refined.observed, ref, np.nan)
    return tri[np.isfinite(tri)], ref[np.isfinite(ref)], p3.left_right_swaps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("/tmp/eh_table2"))
    parser.add_argument("--clips", nargs="+", default=["tagging:1", "fencing:2"], help="scene:seed")
    parser.add_argument("--frames", type=int, default=60)
    args = parser.parse_args()
    args.root.mkdir(parents=True, exist_ok=True)
    clips = [ensure_clip(args.root, s.split(":")[0], int(s.split(":")[1]), args.frames) for s in args.clips]
    full = RefinementWeights()
    configs = [Config(f"{n} exo, all losses", n) for n in (4, 8, 12)]
    configs += [Config(f"12 exo, no {name}", 12, dataclasses.replace(full, **{name: 0.0})) for name in ABLATIONS]
    before = RefinementWeights(temporal=1.0)  # the default before the noise-aware triangulation
    configs += [Config("12 exo, no swap fix", 12, triangulation=(("fix_left_right_swaps", False),)),
                Config("12 exo, before", 12, before, triangulation=OFFICIAL, weigh_by_uncertainty=False),
                Config("4 exo, before", 4, before, triangulation=OFFICIAL, weigh_by_uncertainty=False)]
    prepared = [(clip, *poses2d_of(clip)) for clip in clips]
    print(f"\n{'setting':<24} {'triangulated cm':>16} {'refined cm':>11} {'joints':>7} {'swaps':>6}")
    for config in configs:
        measured = [errors(clip, manifest, cameras, p2, config) for clip, manifest, cameras, p2 in prepared]
        tri, ref = np.concatenate([m[0] for m in measured]), np.concatenate([m[1] for m in measured])
        swaps = sum(m[2] for m in measured)
        print(f"{config.label:<24} {100 * tri.mean():>16.2f} {100 * ref.mean():>11.2f} {ref.size:>7d} {swaps:>6d}",
              flush=True)
    print(f"# clips: {', '.join(c.name for c in clips)}; MPJPE over the joints triangulation found valid")


if __name__ == "__main__":
    main()
