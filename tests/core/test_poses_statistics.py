"""``eh_core.poses.refinement_statistics``: the figures poses_3d_refined reports, on known input."""

from __future__ import annotations

import numpy as np
import pytest

from eh_core.poses import Poses3D, Poses3DRefined, refinement_statistics
from eh_core.synth.skeleton_track import walking_skeleton


def _pair(truth: np.ndarray, observed: np.ndarray, valid: np.ndarray):
    """Poses3D of ``observed`` and Poses3DRefined of ``truth``, one person, frames in reverse row
    order (the statistics must sort each track by frame)."""
    T = truth.shape[0]
    frame = np.arange(T)[::-1].copy()
    person = np.zeros(T, dtype=np.int64)
    p3 = Poses3D(person=person, frame=frame, joints=observed[::-1].copy(), valid=valid[::-1].copy(),
                 observed=np.ones((T, 17, 2), bool), inliers=np.ones((T, 17, 2), bool),
                 reprojection_error_px=np.zeros((T, 17)), uncertainty_m=np.full((T, 17), np.nan), views=["a", "b"],
                 settings={})
    pr = Poses3DRefined(person=person, frame=frame, joints=truth[::-1].copy(), observed=valid[::-1].copy(),
                        weights={}, temporal_order=2, limb_names=[], limb_lengths={}, reports={})
    return p3, pr


def test_statistics_of_a_rigid_refinement_of_a_shifted_track():
    truth = walking_skeleton(40, fps=20.0)
    valid = np.ones(truth.shape[:2], bool)
    valid[5, 3] = False  # an invalid joint: not in the change figure, NaN joints not in the CoV
    observed = truth + np.array([0.03, 0.0, 0.04])  # every joint 5 cm off
    observed[5, 3] = np.nan
    jitter = np.random.default_rng(0).normal(0.0, 0.01, truth.shape)
    stats = refinement_statistics(*_pair(truth, observed, valid))
    assert stats["limb_cov_max"] < 1e-12 and stats["limb_cov_median"] < 1e-12  # rigid refined walk
    assert stats["limb_cov_median_before"] < 1e-12  # a shifted rigid walk is rigid too
    assert stats["change_m_mean"] == pytest.approx(0.05, abs=1e-12)  # exactly the 5 cm shift
    noisy = refinement_statistics(*_pair(truth, observed + jitter, valid))
    # 1 cm jitter on 25-50 cm limbs: length CoV of a few percent, well above zero
    assert 0.01 < noisy["limb_cov_median_before"] < 0.2


def test_statistics_are_nan_without_data():
    truth = walking_skeleton(10, fps=20.0)
    valid = np.zeros(truth.shape[:2], bool)
    stats = refinement_statistics(*_pair(np.full_like(truth, np.nan), np.full_like(truth, np.nan), valid))
    assert all(np.isnan(v) for v in stats.values()), stats
