"""Accuracy and speed of the 3D-pose refinement (eq. 1) on a synthetic walking track.

    .venv/bin/python benchmarks/pose_refinement.py [--frames 600] [--seeds 3]

Ground truth: ``eh_core.skeleton.walking_skeleton`` (rigid, symmetric COCO-17 walker, 30 fps).
Input: the track with 1.5 cm Gaussian noise per coordinate, 5 % of joint-frames moved 20-50 cm
(outliers that slipped through RANSAC) and ~8 % of joint-frames missing in 3-20 frame gaps. For
the default weights, the official-code-like velocity term, and each term ablated, prints MPJPE
(all joints, inside gaps, at outliers), limb-length coefficient of variation, left/right
asymmetry, iterations and wall time. The limb and symmetry defaults of ``RefinementWeights``
were chosen from these figures. Temporal weights are given per 30 fps frame of the walk, as they
were tuned, and converted to the refinement's 0.05 s time unit by (20 / 30)^2k (k the order).
"""

from __future__ import annotations

import single_thread  # noqa: F401  (first: one BLAS thread, set before numpy loads)

import argparse
import os
import time

import numpy as np

from eh_core.pose_refinement import RefinementWeights, refine_track
from eh_core.metrics.joints import mpjpe
from eh_core.skeleton import SYMMETRIC_LIMB_PAIRS, limb_length_cov, limb_lengths
from eh_core.synth.skeleton_track import corrupt_track, walking_skeleton


def asymmetry_mm(poses) -> float:
    lengths = limb_lengths(poses)
    pairs = SYMMETRIC_LIMB_PAIRS
    return float(np.nanmean(np.abs(lengths[:, pairs[:, 0]] - lengths[:, pairs[:, 1]])) * 1000)


FPS = 30.0  # walking_skeleton's frame rate


def per_walk_frame(temporal: float, order: int, **others) -> RefinementWeights:
    """Weights with ``temporal`` given per 30 fps frame (the refinement's unit is 0.05 s)."""
    return RefinementWeights(temporal=temporal * (20.0 / FPS) ** (2 * order), **others)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    truth = walking_skeleton(args.frames)
    settings = [
        ("acceleration, w_t=10 (walk-tuned)", per_walk_frame(10, 2), 2),
        ("w_t=1 per 0.05 s (the default until 2026-12-25)", RefinementWeights(temporal=1.0), 2),
        ("velocity term, all weights 1", per_walk_frame(1, 1, limb=1, symmetry=1), 1),
        ("velocity term, w_t=1", per_walk_frame(1, 1), 1),
        ("acceleration, w_t=1", per_walk_frame(1, 2), 2),
        ("acceleration, w_t=100", per_walk_frame(100, 2), 2),
        ("no limb term", per_walk_frame(10, 2, limb=0), 2),
        ("no symmetry term", per_walk_frame(10, 2, symmetry=0), 2),
        ("no temporal term", RefinementWeights(temporal=0), 2),
        ("limb 10, symmetry 1", per_walk_frame(10, 2, limb=10, symmetry=1), 2),
    ]
    print(f"{args.frames} frames x 17 joints, mean over {args.seeds} seeds; "
          f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")
    header = f"{'setting':<32} {'MPJPE':>6} {'gaps':>6} {'outl.':>6} {'CoV %':>6} {'asym':>6} {'iter':>5} {'time s':>7}"
    print(header + "\n" + f"{'(mm unless noted)':<32}")
    inputs = [corrupt_track(truth, seed) for seed in range(args.seeds)]
    rows = [("input (observed joints)", [mpjpe(o, truth) * 1000 for o, _, _ in inputs], [np.nan],
             [mpjpe(o[m], truth[m]) * 1000 for o, m, _ in inputs],
             [np.nanmean(limb_length_cov(o)) * 100 for o, _, _ in inputs],
             [asymmetry_mm(o) for o, _, _ in inputs], [0], [0.0])]
    for name, weights, order in settings:
        cols = [[] for _ in range(7)]
        for observed, outlier, gap in inputs:
            start = time.perf_counter()
            result = refine_track(observed, weights, fps=FPS, temporal_order=order)
            elapsed = time.perf_counter() - start
            p = result.poses
            for col, value in zip(cols, (mpjpe(p, truth) * 1000, mpjpe(p[gap], truth[gap]) * 1000,
                                         mpjpe(p[outlier], truth[outlier]) * 1000,
                                         np.nanmean(limb_length_cov(p)) * 100, asymmetry_mm(p),
                                         result.num_evaluations, elapsed)):
                col.append(value)
        rows.append((name, *cols))
    for name, *cols in rows:
        m = [np.mean(c) for c in cols]
        print(f"{name:<32} {m[0]:>6.1f} {m[1]:>6.1f} {m[2]:>6.1f} {m[3]:>6.2f} {m[4]:>6.2f} "
              f"{m[5]:>5.1f} {m[6]:>7.2f}")


if __name__ == "__main__":
    main()
