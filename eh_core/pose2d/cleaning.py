"""Cleaning of top-down 2D poses before triangulation: the official EgoHumans rules.

Per keypoint: confident when its confidence reaches ``min_confidence`` (0.5 for exo views;
``min_confidence_ego`` 0.2 for ego RGB views, whose fisheye crops of nearby people score lower).
Per person-view: dropped when it has ``max_few_keypoints`` (5) or fewer confident keypoints.
Per image: when two people's poses agree with OKS above ``duplicate_oks`` (0.8), one person was
detected twice (two boxes on one body): neither skeleton can be trusted, so both are dropped.

OKS is COCO's, ``mean_j exp(-d_j^2 / (2 s^2 (2 sigma_j)^2))`` over the joints confident in both
poses, ``s^2`` the mean of the two boxes' areas (COCO uses the ground truth's area; neither pose
is ground truth here, so the symmetric choice); 0 when no joint is confident in both.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.skeleton import COCO_OKS_K as COCO_SIGMAS  # cocoapi's sigmas, COCO-17 order

KEPT = ""
NO_ESTIMATE = "no_estimate"
FEW_KEYPOINTS = "few_keypoints"
DUPLICATE = "duplicate"


@dataclasses.dataclass(frozen=True)
class CleaningSettings:
    """Defaults: the official EgoHumans code."""

    min_confidence: float = 0.5  # exo views
    min_confidence_ego: float = 0.2  # ego RGB views
    max_few_keypoints: int = 5  # a person-view with this many confident keypoints or fewer is dropped
    duplicate_oks: float = 0.8  # two poses of one image agreeing more than this: both dropped


@dataclasses.dataclass(frozen=True)
class CleaningResult:
    """confident: (N, 17) bool; kept: (N,) bool; reason: (N,) str ("" when kept, else
    ``no_estimate`` / ``few_keypoints`` / ``duplicate``)."""

    confident: np.ndarray
    kept: np.ndarray
    reason: np.ndarray


def pose_oks(a: np.ndarray, b: np.ndarray, area: float, both: np.ndarray) -> float:
    """OKS of two (17, 2) poses over the joints ``both`` (17,) bool, scale ``area`` (pixels^2)."""
    if not both.any() or not area > 0:
        return 0.0
    d2 = np.sum((a[both] - b[both]) ** 2, axis=1)
    return float(np.mean(np.exp(-d2 / (2.0 * area * (2.0 * COCO_SIGMAS[both]) ** 2))))


def clean_poses(views: np.ndarray, frames: np.ndarray, boxes: np.ndarray, keypoints: np.ndarray,
                is_ego: np.ndarray, settings: CleaningSettings = CleaningSettings()) -> CleaningResult:
    """Apply the rules to N person-views.

    views (N,) str, frames (N,) int, boxes (N, 4) ``[x0, y0, x1, y1]``, keypoints (N, 17, 3)
    ``x, y, conf`` (NaN / 0 = no estimate), is_ego (N,) bool (the lower threshold applies).
    """
    keypoints = np.asarray(keypoints, dtype=np.float64)
    n = len(keypoints)
    threshold = np.where(np.asarray(is_ego, bool), settings.min_confidence_ego, settings.min_confidence)
    finite = np.isfinite(keypoints[..., :2]).all(axis=2)
    conf = np.nan_to_num(keypoints[..., 2], nan=0.0)
    confident = finite & (conf >= threshold[:, None])
    reason = np.full(n, KEPT, dtype=object)
    reason[~finite.any(axis=1)] = NO_ESTIMATE
    reason[(reason == KEPT) & (confident.sum(axis=1) <= settings.max_few_keypoints)] = FEW_KEYPOINTS
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    groups: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(np.asarray(views).tolist(), np.asarray(frames).tolist())):
        if reason[i] == KEPT:
            groups.setdefault((str(key[0]), int(key[1])), []).append(i)
    duplicate = np.zeros(n, bool)
    for rows in groups.values():  # a handful of people per image: the pair loop is tiny
        for p, i in enumerate(rows):
            for j in rows[p + 1:]:
                oks = pose_oks(keypoints[i, :, :2], keypoints[j, :, :2], (area[i] + area[j]) / 2,
                               confident[i] & confident[j])
                if oks > settings.duplicate_oks:
                    duplicate[[i, j]] = True
    reason[duplicate] = DUPLICATE
    return CleaningResult(confident=confident, kept=reason == KEPT, reason=reason.astype(str))
