"""Grid over the refinement weights (eq. 1) on sample clips with ground truth.

    .venv/bin/python benchmarks/refinement_weights.py data_samples/tagging_s01 data_samples/fencing_s02

Runs the annotation chain up to poses_3d with ground-truth camera poses (so the grid sees
only the refinement), then prints MPJPE (cm) of poses_3d and of every weight setting. The
default RefinementWeights were chosen from this table.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from eh_core.boxes import propose_boxes, refine_boxes
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.cylinders import CylinderSettings, compute_cylinders
from eh_core.detection import SimulatedDetector
from eh_core.evaluation.poses import evaluate_poses_3d, evaluate_poses_3d_refined
from eh_core.pose2d import SimulatedPoseEstimator
from eh_core.pose_refinement import RefinementWeights
from eh_core.poses import estimate_poses_2d, refine_poses, triangulate_poses


def triangulated(clip: Path):
    manifest = read_manifest(clip)
    poses = camera_poses_from_ground_truth(clip)
    cylinders = compute_cylinders(poses, {str(k): int(v) for k, v in manifest.wearers.items()}, CylinderSettings())
    proposals = propose_boxes(cylinders, poses, manifest)
    boxes = refine_boxes(proposals, SimulatedDetector().detect(manifest, views=sorted(set(proposals.view.tolist()))))
    return triangulate_poses(estimate_poses_2d(manifest, boxes, SimulatedPoseEstimator()), poses, manifest)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="+", type=Path)
    args = parser.parse_args()
    print("| clip | temporal order | temporal | limb | symmetry | MPJPE cm |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for clip in args.clips:
        poses3d = triangulated(clip)
        print(f"| {clip.name} | poses_3d | | | | {100 * evaluate_poses_3d(poses3d, clip)['mpjpe_m']:.2f} |")
        for order, temporal, limb, symmetry in itertools.product([1, 2], [0.1, 1, 10], [1, 100], [1, 10]):
            weights = RefinementWeights(limb=limb, symmetry=symmetry, temporal=temporal, regularisation=1)
            refined = refine_poses(poses3d, weights, temporal_order=order)
            error = evaluate_poses_3d_refined(refined, clip)["mpjpe_refined_m"]
            print(f"| {clip.name} | {order} | {temporal} | {limb} | {symmetry} | {100 * error:.2f} |", flush=True)


if __name__ == "__main__":
    main()
