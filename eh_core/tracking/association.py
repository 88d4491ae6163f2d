"""Association of tracks with detections: costs, gating, thresholded assignment.

The cost of pairing track ``i`` with detection ``j`` is

    cost = (w2d * c2d + w3d * c3d) / (w2d + w3d)

with ``c2d = 1 - IoU`` (ByteTrack's "fuse score" variant: ``1 - IoU * score``) and
``c3d = min(distance / distance_scale, 1)`` the Euclidean distance of the two 3D roots,
normalised. The weights are normalised to sum 1 so a cost stays in [0, 1] and ByteTrack's
thresholds (0.8, 0.5, 0.7) keep their meaning whatever the weights. Where a root is unknown
(NaN) the pair falls back to ``c2d``. Gating sets a pair's cost to ``inf`` (impossible): 3D
distance above ``max_distance``, or IoU below ``min_iou``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from eh_core.metrics.boxes import box_iou_ltwh

FORBIDDEN = np.inf


def association_cost(
    track_boxes_ltwh: np.ndarray,
    det_boxes_ltwh: np.ndarray,
    det_scores: np.ndarray | None = None,
    track_roots: np.ndarray | None = None,
    det_roots: np.ndarray | None = None,
    *,
    w2d: float = 1.0,
    w3d: float = 0.0,
    distance_scale: float = 1.0,
    max_distance: float = np.inf,
    min_iou: float = 0.0,
) -> np.ndarray:
    """(T, N) cost of tracks (T, 4) ``ltwh`` [roots (T, 3)] against detections (N, 4)
    [scores (N,) to fuse into the IoU, roots (N, 3)]; ``inf`` where gated out."""
    if w2d < 0 or w3d < 0 or w2d + w3d <= 0:
        raise ValueError(f"association weights must be >= 0 and not both 0, got w2d={w2d}, w3d={w3d}")
    iou = box_iou_ltwh(track_boxes_ltwh, det_boxes_ltwh)
    similarity = iou if det_scores is None else iou * np.asarray(det_scores, dtype=np.float64)[None, :]
    cost = 1.0 - similarity
    gated = iou < min_iou
    if track_roots is not None and det_roots is not None and len(cost):
        a = np.asarray(track_roots, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(det_roots, dtype=np.float64).reshape(-1, 3)
        distance = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)  # NaN where a root is unknown
        known = np.isfinite(distance)
        c3d = np.minimum(distance / distance_scale, 1.0)
        mixed = (w2d * cost + w3d * c3d) / (w2d + w3d)
        cost = np.where(known, mixed, cost)
        gated |= known & (distance > max_distance)
    cost[gated] = FORBIDDEN
    return cost


def linear_assignment(cost: np.ndarray, max_cost: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-cost matching where leaving a row and a column unmatched costs ``max_cost``.

    ``cost`` (T, N). Returns ``matches`` (M, 2) of (row, column) with cost <= ``max_cost``, and
    the unmatched rows and columns. This is the semantics of ``lap.lapjv(..., extend_cost=True,
    cost_limit=max_cost)`` that ByteTrack uses, solved with scipy on the matrix augmented by
    one "unmatched" slot per row and per column, each at ``max_cost / 2``: the optimum may
    leave a pair unmatched to match two others, which filtering a plain Hungarian result
    (SORT's way) cannot do.
    """
    if not (np.isfinite(max_cost) and max_cost >= 0):
        raise ValueError(f"linear_assignment: max_cost must be finite and >= 0, got {max_cost}")
    cost = np.asarray(cost, dtype=np.float64)
    T, N = cost.shape
    if T == 0 or N == 0:
        return np.empty((0, 2), dtype=np.int64), np.arange(T), np.arange(N)
    # Pairs above the limit (and forbidden ones) get a finite stand-in that costs more than
    # leaving everything unmatched ((T + N) * max_cost / 2), so the optimum never takes one.
    big = (T + N) * max(max_cost, 1.0) + 1.0
    full = np.full((T + N, N + T), big)
    full[:T, :N] = np.where(cost <= max_cost, cost, big)
    full[:T, N:] = np.where(np.eye(T, dtype=bool), max_cost / 2.0, big)
    full[T:, :N] = np.where(np.eye(N, dtype=bool), max_cost / 2.0, big)
    full[T:, N:] = 0.0
    rows, cols = linear_sum_assignment(full)
    real = (rows < T) & (cols < N)
    rows, cols = rows[real], cols[real]
    ok = cost[rows, cols] <= max_cost
    matches = np.stack([rows[ok], cols[ok]], axis=1).astype(np.int64)
    return matches, np.setdiff1d(np.arange(T), matches[:, 0]), np.setdiff1d(np.arange(N), matches[:, 1])
