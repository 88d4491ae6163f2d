"""Left/right swaps of a top-down estimator, found against the multi-view 3D consensus.

A top-down estimator that mistakes a person's front for their back labels every left joint as
right and the reverse (the synthetic estimator does it to 2 % of its person-views, after HRNet's
known failure). Per joint, RANSAC cannot tell: the mirrored hip lies 20-30 cm from the true one,
a few pixels at 5 m, well within the inlier threshold, so a swapped view pulls the hips and
shoulders of every frame it is in. Per skeleton the swap is plain: against the 3D joints that the
other views agree on, the mirrored keypoints fit and the given ones do not, at the wrists, knees
and ankles as much as at the hips. ``mirrored_views`` makes that test for every 2D pose:
reproject the 3D joints into the view, score the keypoints as given and mirrored (``COCO_FLIP``)
by a capped squared error in units of each keypoint's expected error, and call the view swapped
when the mirrored score is below ``ratio`` times the given one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.skeleton import COCO_FLIP


@dataclasses.dataclass(frozen=True)
class SwapSettings:
    """cap_sigmas: a keypoint's squared error counts at most ``cap_sigmas**2`` (an outlier is one
        bad keypoint, not a swap); ratio: mirrored score / given score below this is a swap;
    min_joints: keypoints scored both ways (confident in 2D, valid in 3D) for a decision."""

    cap_sigmas: float = 6.0
    ratio: float = 0.8
    min_joints: int = 6


def swap_scores(keypoints: np.ndarray, confident: np.ndarray, projected: np.ndarray, valid3d: np.ndarray,
                noise_px: np.ndarray, cap_sigmas: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scores of N 2D poses as given and mirrored against their 3D joints' projections.

    keypoints (N, 17, 2) pixels; confident (N, 17) bool; projected (N, 17, 2) the 3D joints in
    the same views (NaN where not projectable); valid3d (N, 17) bool; noise_px (N, 17) expected
    errors. Returns (given (N,), mirrored (N,), scored joints (N,)): sums of
    ``min(|e| / noise, cap)^2`` over the joints scored both ways."""
    ok = np.isfinite(projected).all(2) & valid3d
    scored = confident & confident[:, COCO_FLIP] & ok  # both labellings score the same joints
    cap2 = float(cap_sigmas) ** 2

    def score(kp: np.ndarray, noise: np.ndarray) -> np.ndarray:
        e2 = ((kp - projected) ** 2).sum(2) / noise**2
        return np.where(scored, np.minimum(np.nan_to_num(e2, nan=cap2), cap2), 0.0).sum(1)

    given = score(keypoints, noise_px)
    mirrored = score(keypoints[:, COCO_FLIP], noise_px[:, COCO_FLIP])
    return given, mirrored, scored.sum(1)


def mirrored_views(keypoints, confident, projected, valid3d, noise_px,
                   settings: SwapSettings = SwapSettings()) -> np.ndarray:
    """(N,) bool: the 2D pose is left/right swapped (arguments as ``swap_scores``)."""
    given, mirrored, count = swap_scores(keypoints, confident, projected, valid3d, noise_px, settings.cap_sigmas)
    return (count >= settings.min_joints) & (mirrored < settings.ratio * given)
