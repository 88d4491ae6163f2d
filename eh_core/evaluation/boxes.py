"""``boxes_2d`` against a synthetic clip's ground truth (``gt/boxes2d.parquet``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.boxes import Boxes2D, match_boxes
from eh_core.capture.groundtruth import GTBoxes2D, read_product_file

MATCH_MIN_IOU = 0.1  # a GT box and an estimate overlapping less than this are not a pair


def ground_truth_boxes(gt_capture_dir: Path) -> tuple:
    """(view (M,), frame (M,), person (M,), box (M, 4)) of ``gt/boxes2d.parquet``: the visible
    silhouette's box, NaN where the person is not visible."""
    gt = read_product_file(Path(gt_capture_dir) / "gt" / "boxes2d.parquet", GTBoxes2D)
    return gt.view, gt.frame, gt.person_id, gt.box_visible


def matched_pairs(boxes: Boxes2D, truth: tuple) -> tuple[Boxes2D, np.ndarray, np.ndarray, np.ndarray]:
    """The evaluation's matching: per view and frame, the truth boxes that are finite against the
    estimated boxes marked ``visible``, Hungarian on IoU (pairs >= ``MATCH_MIN_IOU``).

    ``truth``: (view (M,), frame (M,), person (M,), box (M, 4)). Returns (the visible estimates,
    truth rows (P,), rows of those estimates (P,), IoU (P,)), grouped by view and frame."""
    t_view, t_frame, _, t_box = (np.asarray(a) for a in truth)
    t_box = t_box.astype(np.float64).reshape(-1, 4)
    est = boxes.select(np.asarray(boxes.visible, bool))
    gt_groups: dict[tuple[str, int], list[int]] = {}
    for i in np.flatnonzero(np.all(np.isfinite(t_box), axis=1)):
        gt_groups.setdefault((str(t_view[i]), int(t_frame[i])), []).append(i)
    est_groups: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(est.view.tolist(), est.frame.tolist())):
        est_groups.setdefault((str(key[0]), int(key[1])), []).append(i)
    gt_rows, est_rows, ious = [], [], []
    for key, gi in gt_groups.items():
        ei = np.asarray(est_groups.get(key, []), dtype=np.int64)
        gi_arr = np.asarray(gi)
        a, b, iou = match_boxes(t_box[gi_arr], est.boxes[ei], MATCH_MIN_IOU)
        gt_rows.append(gi_arr[a])
        est_rows.append(ei[b])
        ious.append(iou)

    def joined(parts: list[np.ndarray], dtype) -> np.ndarray:
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    return est, joined(gt_rows, np.int64), joined(est_rows, np.int64), joined(ious, np.float64)


def evaluate_boxes(boxes: Boxes2D, gt_capture_dir: Path, truth: tuple | None = None) -> dict[str, float]:
    """Per view and frame, GT boxes with a visible silhouette (``box_visible`` finite) are matched
    to the estimated boxes marked ``visible`` by Hungarian on IoU (pairs >= 0.1; :func:`matched_pairs`).

    Keys: ``box_iou_mean`` (mean IoU of the pairs), ``box_id_accuracy`` (fraction of pairs whose
    person ids agree), ``box_recall`` (pairs / visible GT boxes), ``box_precision`` (pairs /
    estimated boxes), ``box_iou_mean_refined`` (pairs whose estimate was refined by a
    detection), ``box_gt_count``, ``box_estimated_count``. NaN when there is no pair.
    ``truth``: (view (M,), frame (M,), person (M,), box (M, 4)) instead of ``gt/`` (e.g. the
    release's ``processed_data/bboxes``, ``eh_core.evaluation.release``).
    """
    if truth is None:
        truth = ground_truth_boxes(gt_capture_dir)
    est, gt_rows, est_rows, iou_all = matched_pairs(boxes, truth)
    t_person, t_box = np.asarray(truth[2]), np.asarray(truth[3]).astype(np.float64).reshape(-1, 4)
    ids = t_person[gt_rows] == est.person[est_rows]
    ref = np.asarray(est.matched, bool)[est_rows]
    n_gt, n_est = int(np.all(np.isfinite(t_box), axis=1).sum()), int(est.num_rows)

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
