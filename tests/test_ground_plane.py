"""Ground-plane RANSAC, the z-up world it defines, and the head-height check (synthetic scenes)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eh_core.alignment import rotation_error_deg
from eh_core.ground_plane import (
    GroundPlane,
    GroundPlaneError,
    check_head_heights,
    fit_ground_plane,
    gravity_aligned_world,
)

# The scene's world: floor tilted 3 deg from the xy plane (an SfM world after a rough VIO
# alignment), 0.4 m below the origin.
TILT = Rotation.from_rotvec(np.radians([3.0, -2.0, 0.0]))
FLOOR_NORMAL = TILT.apply([0.0, 0.0, 1.0])
FLOOR_OFFSET = 0.4  # normal @ x + 0.4 = 0


def scene(rng: np.random.Generator, floor=2000, wall=3000, clutter=600):
    """(N, 3) points: a noisy floor, a bigger wall, random clutter; and the floor mask."""
    u = rng.uniform(-5, 5, size=(floor, 2))
    floor_pts = TILT.apply(np.c_[u, np.zeros(floor)]) - FLOOR_OFFSET * FLOOR_NORMAL
    floor_pts += rng.normal(scale=0.01, size=floor_pts.shape)  # 1 cm SfM noise
    # A wall at x = 5 (in the tilted frame), 0-3 m high: more points than the floor.
    w = np.c_[np.full(wall, 5.0), rng.uniform(-5, 5, wall), rng.uniform(0.05, 3.0, wall)]
    wall_pts = TILT.apply(w) - FLOOR_OFFSET * FLOOR_NORMAL + rng.normal(scale=0.01, size=(wall, 3))
    clutter_pts = TILT.apply(rng.uniform([-5, -5, 0.2], [5, 5, 2.5], size=(clutter, 3)))
    clutter_pts -= FLOOR_OFFSET * FLOOR_NORMAL
    points = np.concatenate([floor_pts, wall_pts, clutter_pts])
    is_floor = np.r_[np.ones(floor, bool), np.zeros(wall + clutter, bool)]
    return points, is_floor


def test_floor_found_with_up_prior_despite_bigger_wall():
    rng = np.random.default_rng(0)
    points, is_floor = scene(rng)
    plane = fit_ground_plane(points, up=[0.0, 0.0, 1.0])
    # 2000 points with 1 cm noise: the trimmed fit is good to ~0.03 deg / 1 mm over 6 seeds;
    # 0.1 deg / 3 mm leave a 3x margin.
    assert angle_to_floor_deg(plane) < 0.1
    assert plane.offset == pytest.approx(FLOOR_OFFSET, abs=0.003)
    # Every floor point is within 10 cm (10 sigma); clutter starts 20 cm up, the wall's
    # foot at 5 cm: only the lowest wall points may join.
    assert plane.inliers[is_floor].all()
    assert np.count_nonzero(plane.inliers & ~is_floor) < 0.02 * len(points)


def test_trimmed_refit_removes_the_wall_foot_bias():
    """The wall's lowest 5 cm lie inside the 10 cm band: a plain least-squares refit (the
    official code's) tilts towards them by ~0.1-0.2 deg, the trimmed refit does not."""
    rng = np.random.default_rng(4)
    points, _ = scene(rng)
    plain = fit_ground_plane(points, up=[0.0, 0.0, 1.0], trim=False)
    trimmed = fit_ground_plane(points, up=[0.0, 0.0, 1.0])
    assert angle_to_floor_deg(plain) > 0.1
    assert angle_to_floor_deg(trimmed) < 0.5 * angle_to_floor_deg(plain)


def angle_to_floor_deg(plane: GroundPlane) -> float:
    return float(np.degrees(np.arccos(np.clip(plane.normal @ FLOOR_NORMAL, -1.0, 1.0))))


def test_without_prior_the_bigger_plane_wins():
    """Why the up prior exists: with more wall than floor points, plain RANSAC picks the wall."""
    rng = np.random.default_rng(1)
    points, _ = scene(rng)
    plane = fit_ground_plane(points)
    assert abs(plane.normal @ FLOOR_NORMAL) < np.sin(np.radians(1.0))  # perpendicular to floor


def test_gravity_aligned_world_puts_heads_above_ground():
    rng = np.random.default_rng(2)
    points, is_floor = scene(rng)
    plane = fit_ground_plane(points, up=[0.0, 0.0, 1.0])
    heads = TILT.apply(np.c_[rng.uniform(-3, 3, (40, 2)), rng.uniform(1.5, 1.8, 40)])
    heads -= FLOOR_OFFSET * FLOOR_NORMAL
    for given in (plane, plane.flipped()):  # the normal's sign must not matter
        T = gravity_aligned_world(given, head_positions=heads)
        assert T.scale == 1.0 and np.linalg.det(T.R) == pytest.approx(1.0, abs=1e-12)
        ground = T.apply(points[is_floor])
        # Floor at z = 0 (fitted plane within ~1 mm), heads at their true height: 0.1 deg of
        # tilt over 4 m of horizontal distance is 7 mm, so 1 cm.
        assert np.abs(np.median(ground[:, 2])) < 0.003
        true_heights = (heads + FLOOR_OFFSET * FLOOR_NORMAL) @ FLOOR_NORMAL
        np.testing.assert_allclose(T.apply(heads)[:, 2], true_heights, atol=0.01)
    # The smallest rotation: a 3.6 deg tilt is undone by a 3.6 deg rotation, no spin about z.
    tilt_deg = np.degrees(TILT.magnitude())
    assert rotation_error_deg(np.eye(3), T.R) == pytest.approx(tilt_deg, abs=0.2)


def test_gravity_aligned_world_upside_down_plane():
    plane = GroundPlane(np.array([0.0, 0.0, -1.0]), 2.0, np.zeros(0, bool))  # z = 2, normal down
    T = gravity_aligned_world(plane)
    x = np.array([[1.0, 2.0, 2.0], [0.0, 0.0, 1.0]])
    # Exact geometry: the plane point goes to z = 0, the point 1 m below it (along -z, which
    # is "up" for this normal) to z = +1.
    np.testing.assert_allclose(T.apply(x)[:, 2], [0.0, 1.0], atol=1e-12)


def test_head_height_check():
    plane = GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(0, bool))
    heads = np.array([[0.0, 0.0, 1.6], [1.0, 0.0, 1.7], [np.nan, np.nan, np.nan]])
    ok = check_head_heights(plane, heads)
    assert ok.passed and ok.median_height == pytest.approx(1.65)
    # A plane fitted to a wall x = 0: heads are 0 and 3 m from it, not at head height.
    heads[1, 0] = 3.0
    wall = GroundPlane(np.array([1.0, 0.0, 0.0]), 0.0, np.zeros(0, bool))
    bad = check_head_heights(wall, heads, names=["aria01", "aria02", "aria03"])
    assert not bad.passed
    assert "aria01" in bad.message and "2 of 2" in bad.message
    assert not check_head_heights(plane, np.full((2, 3), np.nan)).passed


def test_degenerate_and_missing_ground():
    with pytest.raises(GroundPlaneError, match="at least 3"):
        fit_ground_plane(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    line = np.outer(np.linspace(0, 1, 50), [1.0, 1.0, 0.0])
    with pytest.raises(GroundPlaneError, match="collinear"):
        fit_ground_plane(line)
    with pytest.raises(GroundPlaneError, match="shape"):
        fit_ground_plane(np.zeros((10, 2)))
    # Only a wall: no plane within 30 deg of up holds any points -> no ground.
    rng = np.random.default_rng(3)
    wall = np.c_[np.zeros(500), rng.uniform(-5, 5, 500), rng.uniform(0, 3, 500)]
    with pytest.raises(GroundPlaneError, match="no ground plane"):
        fit_ground_plane(wall, up=[0.0, 0.0, 1.0])
    # A sparse random cloud: no plane reaches min_inliers.
    cloud = rng.uniform(-5, 5, size=(300, 3))
    with pytest.raises(GroundPlaneError, match="fewer than 100"):
        fit_ground_plane(cloud, threshold=0.01, min_inliers=100)
