"""``boxes_2d`` against a synthetic clip's ground truth (``gt/boxes2d.parquet``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.boxes import Boxes2D, match_boxes
from eh_core.capture.groundtruth import GTBoxes2D, read_product_file

MATCH_MIN_IOU = 0.1  # a GT box and an estimate overlapping less than this are not a pair


def evaluate_boxes(boxes: Boxes2D, gt_capture_dir: Path, truth: tuple | None = None) -> dict[str, float]:
    """Per view and frame, GT boxes with a visible silhouette (``box_visible`` finite) are matched
    to the estimated boxes marked ``visible`` by Hungarian on IoU (pairs >= 0.1).

    Keys: ``box_iou_mean`` (mean IoU of the pairs), ``box_id_accuracy`` (fraction of pairs whose
    person ids agree), ``box_recall`` (pairs / visible GT boxes), ``box_precision`` (pairs /
    estimated boxes), ``box_iou_mean_refined`` (pairs whose estimate was refined by a
    detection), ``box_gt_count``, ``box_estimated_count``. NaN when there is no pair.
    ``truth``: (view (M,), frame (M,), person (M,), box (M, 4)) instead of ``gt/`` (e.g. the
    release's ``processed_data/bboxes``, ``eh_core.evaluation.release``).
    """
    if truth is None:
        gt = read_product_file(Path(gt_capture_dir) / "gt" / "boxes2d.parquet", GTBoxes2D)
        truth = (gt.view, gt.frame, gt.person_id, gt.box_visible)
    t_view, t_frame, t_person, t_box = (np.asarray(a) for a in truth)
    t_box = t_box.astype(np.float64).reshape(-1, 4)
    est = boxes.select(np.asarray(boxes.visible, bool))
    gt_ok = np.all(np.isfinite(t_box), axis=1)
    gt_groups: dict[tuple[str, int], list[int]] = {}
    for i in np.flatnonzero(gt_ok):
        gt_groups.setdefault((str(t_view[i]), int(t_frame[i])), []).append(i)
    est_groups: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(est.view.tolist(), est.frame.tolist())):
        est_groups.setdefault((str(key[0]), int(key[1])), []).append(i)
    est_boxes = est.boxes
    ious, same_id, refined = [], [], []
    for key, gi in gt_groups.items():
        ei = np.asarray(est_groups.get(key, []), dtype=np.int64)
        gi_arr = np.asarray(gi)
        a, b, iou = match_boxes(t_box[gi_arr], est_boxes[ei], MATCH_MIN_IOU)
        ious.append(iou)
        same_id.append(t_person[gi_arr[a]] == est.person[ei[b]])
        refined.append(est.matched[ei[b]])
    iou_all = np.concatenate(ious) if ious else np.zeros(0)
    ids = np.concatenate(same_id) if same_id else np.zeros(0, bool)
    ref = np.concatenate(refined) if refined else np.zeros(0, bool)
    n_gt, n_est = int(gt_ok.sum()), int(est.num_rows)

    def mean(x: np.ndarray) -> float:
        return float(np.mean(x)) if len(x) else float("nan")

    return {
        "box_iou_mean": mean(iou_all),
        "box_id_accuracy": mean(ids.astype(float)),
        "box_recall": len(iou_all) / n_gt if n_gt else float("nan"),
        "box_precision": len(iou_all) / n_est if n_est else float("nan"),
        "box_iou_mean_refined": mean(iou_all[ref]),
        "box_gt_count": float(n_gt),
        "box_estimated_count": float(n_est),
    }
