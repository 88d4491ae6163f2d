"""Box overlap, the similarity every 2D tracking metric and tracker here is built on."""

from __future__ import annotations

import numpy as np

_EPS = np.finfo(float).eps


def ltwh_to_xyxy(boxes_ltwh: np.ndarray) -> np.ndarray:
    """(N, 4) ``left, top, width, height`` -> (N, 4) ``x0, y0, x1, y1`` (pixels)."""
    boxes = np.asarray(boxes_ltwh, dtype=np.float64).reshape(-1, 4)
    return np.concatenate([boxes[:, :2], boxes[:, :2] + boxes[:, 2:]], axis=1)


def box_iou_xyxy(a_xyxy: np.ndarray, b_xyxy: np.ndarray) -> np.ndarray:
    """(N, 4), (M, 4) corner boxes -> (N, M) intersection over union in [0, 1].

    A box of zero or negative area overlaps nothing (IoU 0), as in TrackEval's
    ``_BaseDataset._calculate_box_ious`` (same float64 operations and epsilon guards, so the
    metrics reproduce its numbers to the last bits).
    """
    a = np.asarray(a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b_xyxy, dtype=np.float64).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.maximum(hi - lo, 0.0)
    intersection = wh[..., 0] * wh[..., 1]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - intersection
    intersection[area_a <= _EPS, :] = 0.0
    intersection[:, area_b <= _EPS] = 0.0
    degenerate = union <= _EPS
    intersection[degenerate] = 0.0
    union[degenerate] = 1.0
    return intersection / union


def box_iou_ltwh(a_ltwh: np.ndarray, b_ltwh: np.ndarray) -> np.ndarray:
    """(N, 4), (M, 4) ``left, top, width, height`` boxes -> (N, M) IoU (see :func:`box_iou_xyxy`)."""
    return box_iou_xyxy(ltwh_to_xyxy(a_ltwh), ltwh_to_xyxy(b_ltwh))
