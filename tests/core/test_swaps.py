"""Left/right swaps of a 2D estimator found against the 3D joints (eh_core.pose2d.swaps)."""

from __future__ import annotations

import numpy as np

from eh_core.cameras import PinholeCamera, PosedCamera
from eh_core.pose2d.swaps import SwapSettings, mirrored_views, swap_scores
from eh_core.skeleton import COCO_FLIP, expected_keypoint_error_px
from eh_core.synth.skeleton_track import walking_skeleton


def _views(num_frames: int = 20):
    """A walking person's joints (T, 17, 3) seen from the side-front at 5 m by a 1000 px camera."""
    joints = walking_skeleton(num_frames, fps=20.0)
    centre = joints[:, 11:13].reshape(-1, 3).mean(0)
    camera = PosedCamera.look_at(PinholeCamera(np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]]), 1280, 720),
                                 centre + np.array([3.0, 4.0, 0.5]), target=centre)
    projected = camera.world_to_pixel(joints.reshape(-1, 3)).reshape(num_frames, 17, 2)
    lo, hi = np.nanmin(projected, axis=1), np.nanmax(projected, axis=1)
    boxes = np.concatenate([lo, hi], axis=1)
    return projected, expected_keypoint_error_px(boxes)


def test_a_mirrored_pose_is_found_and_an_honest_one_is_not():
    rng = np.random.default_rng(0)
    projected, sigma = _views()
    honest = projected + rng.normal(0.0, 1.0, projected.shape) * sigma[..., None]
    confident = np.ones(honest.shape[:2], bool)
    valid = np.ones_like(confident)
    swapped = honest[:, COCO_FLIP]
    assert not mirrored_views(honest, confident, projected, valid, sigma).any()
    assert mirrored_views(swapped, confident, projected, valid, sigma).all()
    # A single gross outlier is capped: one joint cannot make an honest pose look mirrored.
    outlier = honest.copy()
    outlier[:, 9] += 200.0
    assert not mirrored_views(outlier, confident, projected, valid, sigma).any()
    # Too few joints scored both ways (confident in 2D, valid in 3D): no decision.
    few = np.zeros_like(valid)
    few[:, 11:13] = True
    assert not mirrored_views(swapped, confident, projected, few, sigma, SwapSettings(min_joints=6)).any()


def test_scores_count_the_same_joints_both_ways():
    projected, sigma = _views(3)
    confident = np.ones(projected.shape[:2], bool)
    confident[:, 9] = False  # left wrist not confident: neither wrist is scored, either way
    given, mirrored, count = swap_scores(projected, confident, projected, np.ones_like(confident), sigma, 6.0)
    assert count.tolist() == [15, 15, 15]
    assert np.allclose(given, 0.0) and (mirrored > 0).all()
