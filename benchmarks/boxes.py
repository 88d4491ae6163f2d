"""Cylinder proposals + detector refinement on sample clips, scored against gt/.

    .venv/bin/python benchmarks/boxes.py data_samples/tagging_s01 data_samples/fencing_s02 [--sfm]
        [--temporal-weight 0 1] [--depth-order on off] [--head-weight 0 1]

Camera poses from the gt oracle (``camera_poses_from_ground_truth``) and, with ``--sfm``, from
``eh_core.calibration.solve.solve_camera_poses`` (slow). Prints one table row per clip and source.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from eh_core.boxes import BoxSettings, propose_boxes, refine_boxes
from eh_core.calibration.solve import solve_camera_poses
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.cylinders import compute_cylinders
from eh_core.detection import SimulatedDetector
from eh_core.evaluation.boxes import evaluate_boxes


def run(clip_dir: Path, source: str, temporal_weights=(BoxSettings.temporal_weight,),
        depth_orders=(BoxSettings.depth_order,), head_weights=(BoxSettings.head_weight,)) -> list[dict]:
    manifest = read_manifest(clip_dir)
    t0 = time.perf_counter()
    if source == "gt":
        poses = camera_poses_from_ground_truth(clip_dir)
    else:
        poses = solve_camera_poses(manifest)
    t1 = time.perf_counter()
    cyl = compute_cylinders(poses, {str(k): int(v) for k, v in manifest.wearers.items()})
    proposals = propose_boxes(cyl, poses, manifest)
    detections = SimulatedDetector().detect(manifest)
    out = []
    for weight, depth_order, head in ((w, d, h) for w in temporal_weights for d in depth_orders for h in head_weights):
        t1b = time.perf_counter()
        boxes = refine_boxes(proposals, detections, temporal_weight=weight, depth_order=depth_order, head_weight=head)
        t2 = time.perf_counter()
        scores = evaluate_boxes(boxes, clip_dir)
        out.append(dict(clip=manifest.clip, poses=source, tw=weight, depth="on" if depth_order else "off", hw=head,
                        proposals=boxes.num_rows,
                        matched=int(boxes.matched.sum()), visible=int(boxes.visible.sum()), iou=scores["box_iou_mean"],
                        iou_refined=scores["box_iou_mean_refined"], id_acc=scores["box_id_accuracy"],
                        recall=scores["box_recall"], poses_s=t1 - t0, boxes_s=t2 - t1b))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="+", type=Path)
    parser.add_argument("--sfm", action="store_true", help="also solve camera poses by SfM (minutes)")
    parser.add_argument("--temporal-weight", type=float, nargs="+", default=[BoxSettings.temporal_weight],
                        help="refine_boxes' temporal_weight(s) to compare (0: per-frame matching)")
    parser.add_argument("--depth-order", choices=("on", "off"), nargs="+", default=["on" if BoxSettings.depth_order
                                                                                    else "off"],
                        help="refine_boxes' depth_order setting(s) to compare")
    parser.add_argument("--head-weight", type=float, nargs="+", default=[BoxSettings.head_weight],
                        help="refine_boxes' head_weight(s) to compare (0: the glasses not in the score)")
    args = parser.parse_args()
    depth_orders = [d == "on" for d in args.depth_order]
    print(f"{'clip':16s} {'poses':5s} {'tw':>4s} {'depth':>5s} {'hw':>4s} {'props':>6s} {'matched':>7s} {'visible':>7s} {'IoU':>6s} {'IoU_ref':>7s} "
          f"{'id_acc':>6s} {'recall':>6s} {'poses_s':>7s} {'boxes_s':>7s}")
    for clip in args.clips:
        for source in ("gt", "sfm") if args.sfm else ("gt",):
            for r in run(clip, source, args.temporal_weight, depth_orders, args.head_weight):
                print(f"{r['clip']:16s} {r['poses']:5s} {r['tw']:4g} {r['depth']:>5s} {r['hw']:4g} {r['proposals']:6d} {r['matched']:7d} "
                      f"{r['visible']:7d} {r['iou']:6.3f} {r['iou_refined']:7.3f} {r['id_acc']:6.4f} "
                      f"{r['recall']:6.3f} {r['poses_s']:7.1f} {r['boxes_s']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
