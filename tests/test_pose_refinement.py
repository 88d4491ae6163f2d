"""Refinement of a 3D pose track (eq. 1): better than its input, every term doing its part."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from eh_core.pose_refinement import (
    RefinementWeights,
    _check_inputs,
    _interpolate_gaps,
    _Problem,
    refine_track,
)
from eh_core.skeleton import (
    LIMB_JOINTS,
    SYMMETRIC_LIMB_PAIRS,
    corrupt_track,
    limb_length_cov,
    limb_lengths,
    mpjpe,
    walking_skeleton,
)


def _asymmetry(poses):
    lengths = limb_lengths(poses)
    return np.nanmean(np.abs(lengths[:, SYMMETRIC_LIMB_PAIRS[:, 0]] - lengths[:, SYMMETRIC_LIMB_PAIRS[:, 1]]))


@pytest.fixture(scope="module")
def walk():
    truth = walking_skeleton(300)  # 10 s at 30 fps
    observed, outlier, gap = corrupt_track(truth)
    return truth, observed, outlier, gap


# The slow 30 fps walk wants more smoothing than the default (chosen on the 20 fps sample clips,
# whose runners and lunges 10 over-smooths): the weight it was tuned with.
WALK_WEIGHTS = RefinementWeights(temporal=10.0)


@pytest.fixture(scope="module")
def refined(walk):
    return refine_track(walk[1], WALK_WEIGHTS)


def test_walking_skeleton_is_rigid_and_symmetric():
    truth = walking_skeleton(90)
    assert np.nanmax(limb_length_cov(truth)) < 1e-12  # rigid by construction
    assert _asymmetry(truth) < 1e-12
    assert truth[:, :, 2].min() > 0.0  # above the ground


def test_refinement_beats_its_input_and_fills_gaps(walk, refined):
    truth, observed, outlier, gap = walk
    assert refined.success, refined.message
    assert np.isfinite(refined.poses).all()  # every gap is filled
    # Input: ~24 mm noise per joint plus 20-50 cm outliers (MPJPE ~38 mm on the seen joints).
    # Refined: measured 13-15 mm overall over three seeds; the bound leaves room for solver changes.
    assert mpjpe(observed, truth) > 0.030
    assert mpjpe(refined.poses, truth) < 0.016
    assert mpjpe(refined.poses[outlier], truth[outlier]) < 0.035  # outliers pulled back (24-28 mm)
    # 3-20 frame gaps bridged: ~35-48 mm over three seeds, against 75-89 mm for linear
    # interpolation of the observations.
    linear = _interpolate_gaps(observed, np.isfinite(observed).all(2))
    assert mpjpe(refined.poses[gap], truth[gap]) < 0.06
    assert mpjpe(refined.poses[gap], truth[gap]) < 0.75 * mpjpe(linear[gap], truth[gap])
    # Limb lengths: the input varies by ~37 % (CoV, outliers included); refined by ~0.1 %.
    assert np.nanmean(limb_length_cov(observed)) > 0.2
    assert np.mean(limb_length_cov(refined.poses)) < 0.005
    true_lengths = limb_lengths(truth[0])
    assert np.abs(refined.limb_lengths - true_lengths).max() < 0.01  # within 1 cm (2-5 mm measured)


def test_every_term_matters(walk, refined):
    truth, observed, _, _ = walk
    base_cov = np.mean(limb_length_cov(refined.poses))
    base_asym = _asymmetry(refined.poses)
    base_mpjpe = mpjpe(refined.poses, truth)

    no_limb = refine_track(observed, dataclasses.replace(WALK_WEIGHTS, limb=0.0)).poses
    assert np.mean(limb_length_cov(no_limb)) > 10 * base_cov  # lengths vary again

    no_symmetry = refine_track(observed, dataclasses.replace(WALK_WEIGHTS, symmetry=0.0)).poses
    assert _asymmetry(no_symmetry) > 2 * base_asym  # left and right drift apart

    no_temporal = refine_track(observed, RefinementWeights(temporal=0.0)).poses
    assert mpjpe(no_temporal, truth) > base_mpjpe + 0.005  # jitter and outliers stay

    # Without the data term nothing ties the track to the observations: the other terms are
    # satisfied by any rigid, smooth motion, so it stays near the (median-filtered) start and
    # its distance to the observations grows.
    seen = np.isfinite(observed).all(2)
    no_data = refine_track(observed, dataclasses.replace(WALK_WEIGHTS, regularisation=0.0)).poses
    assert np.abs(no_data - refined.poses).max() > 0.005
    assert mpjpe(no_data[seen], observed[seen]) > mpjpe(refined.poses[seen], observed[seen])


def test_official_velocity_term_is_available(walk, refined):
    truth, observed, _, gap = walk
    velocity = refine_track(observed, RefinementWeights(temporal=1.0), temporal_order=1)
    assert velocity.success and np.isfinite(velocity.poses).all()
    assert mpjpe(velocity.poses, truth) < mpjpe(observed, truth)
    # Straight-line gap filling is worse on a walking gait than the acceleration term.
    assert mpjpe(velocity.poses[gap], truth[gap]) > mpjpe(refined.poses[gap], truth[gap])


def test_analytic_jacobian_matches_finite_differences():
    truth = walking_skeleton(12)
    observed, _, _ = corrupt_track(truth, seed=3, gap_rate=0.05)
    poses, conf, limbs, pairs = _check_inputs(observed, None, LIMB_JOINTS, SYMMETRIC_LIMB_PAIRS, 0.05)
    for order in (1, 2):
        problem = _Problem(poses, RefinementWeights(), conf, limbs, pairs, 0.05, order)
        x = problem.x0 + np.random.default_rng(order).normal(0, 0.01, problem.x0.size)
        analytic = problem.jacobian(x).toarray()
        h = 1e-7
        numeric = np.empty_like(analytic)
        for k in range(x.size):
            dx = np.zeros_like(x)
            dx[k] = h
            numeric[:, k] = (problem.residuals(x + dx) - problem.residuals(x - dx)) / (2 * h)
        # central differences of smooth residuals: error ~h^2 * curvature, far below 1e-6
        assert np.abs(analytic - numeric).max() < 1e-6


def test_unseen_joint_and_confidence():
    truth = walking_skeleton(60)
    observed = truth.copy()
    observed[:, 0] = np.nan  # the nose is never seen
    confidence = np.ones(truth.shape[:2])
    observed[10, 9] += (0.3, 0.0, 0.0)
    confidence[10, 9] = 0.0  # a zero-confidence observation is ignored, like a missing one
    result = refine_track(observed, confidence=confidence)
    assert np.isnan(result.poses[:, 0]).all()
    assert np.isfinite(result.poses[:, 1:]).all()
    nose_limbs = (LIMB_JOINTS == 0).any(1)
    assert np.isnan(result.limb_lengths[nose_limbs]).all()
    assert np.isfinite(result.limb_lengths[~nose_limbs]).all()
    # exact input: refinement keeps it (a rigid, smooth, symmetric walk satisfies every term
    # up to the walk's own acceleration, a few mm per frame^2 against a strong data term)
    assert mpjpe(result.poses[:, 1:], truth[:, 1:]) < 0.003


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match=r"poses must be \(T, J, 3\)"):
        refine_track(np.zeros((10, 17)))
    with pytest.raises(ValueError, match="confidence must be"):
        refine_track(np.zeros((10, 17, 3)), confidence=np.ones((10, 16)))
    with pytest.raises(ValueError, match="temporal_order"):
        refine_track(np.zeros((10, 17, 3)), temporal_order=3)
    with pytest.raises(ValueError, match="limbs index joints"):
        refine_track(np.zeros((10, 5, 3)))  # COCO-17 limbs on a 5-joint skeleton
    with pytest.raises(ValueError, match="RefinementWeights.limb"):
        RefinementWeights(limb=-1.0)
    empty = refine_track(np.full((5, 17, 3), np.nan))
    assert np.isnan(empty.poses).all() and empty.message == "no observations"
