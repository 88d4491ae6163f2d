"""Grid over the refinement weights (eq. 1) on sample clips with ground truth.

    .venv/bin/python benchmarks/refinement_weights.py data_samples/tagging_s01 data_samples/fencing_s02
    .venv/bin/python benchmarks/refinement_weights.py data_samples/tagging_s01 data_samples/fencing_s02 \
        --orders 2 --temporal 0.2 0.3 0.5 1 --limb 100 --symmetry 10 --uncertainty on off
    .venv/bin/python benchmarks/refinement_weights.py --diagnose data_samples/tagging_s01

Runs the annotation chain up to poses_3d with ground-truth camera poses (so the grid sees
only the refinement), then prints MPJPE (cm) of poses_3d and of every weight setting. The
default RefinementWeights were chosen from this table. The temporal weight is per 0.05 s
(``eh_core.pose_refinement``), i.e. per frame on these 20 fps clips.

``--diagnose``: why the velocity term with weight 10 does badly: per setting, MPJPE with the
soft-L1 data term at 5 cm (the default), 20 cm and effectively quadratic (1 km), whether every
track converged, and the objective E of the result against E of the ground truth (summed over
the persons): a result below the truth's E means the optimum itself, not the solver, is off;
and the truth's temporal term over its data term: how much the term penalises the true motion.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from eh_core.boxes import propose_boxes, refine_boxes
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.cylinders import CylinderSettings, compute_cylinders
from eh_core.detection import SimulatedDetector
from eh_core.evaluation.poses import evaluate_poses_3d, evaluate_poses_3d_refined
from eh_core.pose2d import SimulatedPoseEstimator
from eh_core.capture.groundtruth import GTJoints3D, read_product_file
from eh_core.pose_refinement import RefinementWeights, objective_terms, refine_track
from eh_core.poses import estimate_poses_2d, refine_poses, triangulate_poses


def triangulated(clip: Path):
    manifest = read_manifest(clip)
    poses = camera_poses_from_ground_truth(clip)
    cylinders = compute_cylinders(poses, {str(k): int(v) for k, v in manifest.wearers.items()}, CylinderSettings())
    proposals = propose_boxes(cylinders, poses, manifest)
    boxes = refine_boxes(proposals, SimulatedDetector().detect(manifest, views=sorted(set(proposals.view.tolist()))))
    return manifest, triangulate_poses(estimate_poses_2d(manifest, boxes, SimulatedPoseEstimator()), poses, manifest)


def diagnose(clip: Path) -> None:
    manifest, poses3d = triangulated(clip)
    gt = read_product_file(clip / "gt" / "joints3d.parquet", GTJoints3D)
    truth_of = {(int(p), int(f)): j for p, f, j in zip(gt.person_id, gt.frame, gt.joints)}
    tracks = []
    for person in sorted(set(poses3d.person.tolist())):
        frames, joints = poses3d.track(person)
        rows = np.flatnonzero(poses3d.person == person)
        valid = poses3d.valid[rows[np.argsort(poses3d.frame[rows])]]
        truth = np.stack([truth_of[person, int(f)] for f in frames])
        tracks.append((np.where(valid[..., None], joints, np.nan), valid.astype(float), truth))
    print(f"| {clip.name} order | temporal | data scale m | MPJPE cm | converged | E result | E truth "
          "| truth temporal / data |")
    print("| ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |")
    for order, temporal in [(1, 10.0), (1, 1.0), (2, 1.0), (2, 10.0)]:
        weights = RefinementWeights(temporal=temporal)
        for scale in (0.05, 0.2, 1000.0):
            errors, converged, e_result, e_truth, t_truth, d_truth = [], True, 0.0, 0.0, 0.0, 0.0
            for observed, conf, truth in tracks:
                kwargs = dict(fps=manifest.fps, temporal_order=order, robust_scale_m=scale)
                result = refine_track(observed, weights, conf, **kwargs)
                seen = np.isfinite(observed).all(2)
                errors.append(np.linalg.norm(result.poses - truth, axis=2)[seen])
                converged &= result.success
                e_result += objective_terms(observed, result.poses, weights, conf, **kwargs)["total"]
                at_truth = objective_terms(observed, truth, weights, conf, **kwargs)
                e_truth, t_truth, d_truth = (e_truth + at_truth["total"], t_truth + at_truth["temporal"],
                                             d_truth + at_truth["regularisation"])
            error = 100 * np.concatenate(errors).mean()
            print(f"| {order} | {temporal:g} | {scale:g} | {error:.2f} | {converged} | {e_result:.4f} | {e_truth:.4f} "
                  f"| {t_truth / d_truth:.1f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="+", type=Path)
    parser.add_argument("--diagnose", action="store_true", help="the velocity-term diagnosis table only")
    parser.add_argument("--orders", type=int, nargs="+", default=[1, 2], help="temporal orders of the grid")
    parser.add_argument("--temporal", type=float, nargs="+", default=[0.1, 1, 10], help="temporal weights")
    parser.add_argument("--limb", type=float, nargs="+", default=[1, 100], help="limb weights")
    parser.add_argument("--symmetry", type=float, nargs="+", default=[1, 10], help="symmetry weights")
    parser.add_argument("--uncertainty", choices=("on", "off"), nargs="+", default=["on"],
                        help="refine_poses' weigh_by_uncertainty setting(s)")
    args = parser.parse_args()
    if args.diagnose:
        for clip in args.clips:
            diagnose(clip)
        return
    print("| clip | temporal order | temporal | limb | symmetry | by uncertainty | MPJPE cm |")
    print("| --- | ---: | ---: | ---: | ---: | --- | ---: |")
    for clip in args.clips:
        manifest, poses3d = triangulated(clip)
        print(f"| {clip.name} | poses_3d | | | | | {100 * evaluate_poses_3d(poses3d, clip)['mpjpe_m']:.2f} |")
        for order, temporal, limb, symmetry, by in itertools.product(args.orders, args.temporal, args.limb,
                                                                      args.symmetry, args.uncertainty):
            weights = RefinementWeights(limb=limb, symmetry=symmetry, temporal=temporal, regularisation=1)
            refined = refine_poses(poses3d, weights, temporal_order=order, fps=manifest.fps,
                                   weigh_by_uncertainty=by == "on")
            error = evaluate_poses_3d_refined(refined, clip)["mpjpe_refined_m"]
            print(f"| {clip.name} | {order} | {temporal:g} | {limb:g} | {symmetry:g} | {by} | {100 * error:.2f} |",
                  flush=True)


if __name__ == "__main__":
    main()
