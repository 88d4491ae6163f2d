"""The ground plane of a scene from its SfM points, and the z-up world it defines.

RANSAC is written here (vectorised over all hypotheses) because none of the project's
libraries has a 3D plane RANSAC: OpenCV has none, scipy has none, trimesh's
``points.plane_fit`` is a plain least-squares fit; Open3D / pyntcloud (the official EgoHumans
code uses pyntcloud) would be new heavy dependencies for twenty lines of numpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.alignment import Similarity


class GroundPlaneError(ValueError):
    """No ground plane can be fitted (too few points, degenerate points, no ground points)."""


@dataclasses.dataclass(frozen=True)
class GroundPlane:
    """The plane ``normal @ x + offset = 0``; ``normal`` is a unit vector pointing up."""

    normal: np.ndarray
    """(3,) unit normal."""
    offset: float
    inliers: np.ndarray
    """(N,) bool: the input points within the threshold of the plane."""

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) -> (...): height above the plane along ``normal``."""
        return np.asarray(points, dtype=float) @ self.normal + self.offset

    def flipped(self) -> GroundPlane:
        """The same plane with the normal reversed."""
        return GroundPlane(-self.normal, -self.offset, self.inliers)


def fit_ground_plane(
    points: np.ndarray,
    threshold: float = 0.1,
    iterations: int = 1000,
    seed: int = 0,
    up: np.ndarray | None = None,
    max_tilt_deg: float = 30.0,
    min_inliers: int = 50,
    trim: bool = True,
) -> GroundPlane:
    """RANSAC plane through 3-point samples, refit by least squares on the inliers.

    ``inliers`` of the result are the points within ``threshold`` of the final plane.

    Args:
        points: (N, 3) scene points (e.g. SfM points in a metric world).
        threshold: inlier distance to the plane (world units). 0.1 m is the official EgoHumans
            code's ``max_dist`` for its pyntcloud plane fit.
        iterations: hypotheses. The official code uses pyntcloud's default of 100; 1000 (all
            scored at once) finds a plane holding 30% of the points with probability
            1 - (1 - 0.3^3)^1000 > 0.999 instead of 0.93.
        seed: random seed (the official code seeds numpy with 0 for the same reason).
        up: (3,) rough up direction (e.g. VIO gravity, +z): only planes whose normal is within
            ``max_tilt_deg`` of it count, so a wall cannot win, and the normal points along it.
        max_tilt_deg: see ``up``.
        min_inliers: fewer inliers than this is no ground at all.
        trim: refit once more on the inliers within 3 robust sigmas (see the code); False gives
            the official code's plain least-squares fit on the RANSAC inliers.
    Raises:
        GroundPlaneError: fewer than 3 finite points, all points collinear, or no plane (within
            the tilt limit) with ``min_inliers`` inliers.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GroundPlaneError(f"expected (N, 3) points, got shape {pts.shape}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        raise GroundPlaneError(f"a plane needs at least 3 finite points, got {len(pts)}")
    if up is not None:
        up = np.asarray(up, dtype=float).reshape(3)
        if not np.all(np.isfinite(up)) or np.linalg.norm(up) == 0:
            raise GroundPlaneError(f"up direction {up.tolist()} is not a finite non-zero vector")
        up = up / np.linalg.norm(up)
    finite = np.all(np.isfinite(np.asarray(points, dtype=float)), axis=1)

    rng = np.random.default_rng(seed)
    samples = rng.integers(0, len(pts), size=(iterations, 3))
    p0, p1, p2 = pts[samples[:, 0]], pts[samples[:, 1]], pts[samples[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norms = np.linalg.norm(normals, axis=1)
    extent = np.ptp(pts, axis=0).max()
    valid = norms > 1e-12 * max(extent, 1e-300) ** 2  # not collinear (nor repeated indices)
    if not valid.any():
        raise GroundPlaneError(f"all {len(pts)} points are collinear: no plane")
    normals = normals / np.where(valid, norms, 1.0)[:, None]
    if up is not None:
        cos_tilt = np.abs(normals @ up)
        valid &= cos_tilt >= np.cos(np.radians(max_tilt_deg))
    offsets = -np.einsum("bi,bi->b", normals, p0)

    best_count, best = -1, None
    chunk = max(1, 4_000_000 // len(pts))
    for start in range(0, iterations, chunk):
        sl = slice(start, start + chunk)
        inl = (np.abs(normals[sl] @ pts.T + offsets[sl, None]) < threshold) & valid[sl, None]
        counts = inl.sum(axis=1)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best = int(counts[k]), inl[k]
    if best_count < max(min_inliers, 3):
        where = f" within {max_tilt_deg:g} deg of up {np.round(up, 3).tolist()}" if up is not None else ""
        raise GroundPlaneError(
            f"no ground plane: the best plane{where} holds {max(best_count, 0)} of {len(pts)} points "
            f"within {threshold:g}, fewer than {min_inliers}"
        )

    normal, offset = _least_squares_plane(pts[best])
    if trim:
        # One trimmed refit: points of the 10 cm band that sit off the floor (a wall's foot,
        # low clutter) tilt a plain least-squares plane by tenths of a degree. Keep those within
        # 3 robust sigmas (1.4826 x MAD) of the first fit, and fit again.
        residual = pts[best] @ normal + offset
        sigma = 1.4826 * np.median(np.abs(residual - np.median(residual)))
        keep = np.abs(residual) < min(threshold, 3.0 * sigma)
        if keep.sum() >= 3:
            normal, offset = _least_squares_plane(pts[best][keep])
    if up is not None and normal @ up < 0:
        normal, offset = -normal, -offset
    all_pts = np.asarray(points, dtype=float)
    with np.errstate(invalid="ignore"):
        inliers = finite & (np.abs(np.nan_to_num(all_pts) @ normal + offset) < threshold)
    return GroundPlane(normal, float(offset), inliers)


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Total least squares: the normal is the direction of least variance (SVD)."""
    centroid = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = Vt[-1]
    return normal, float(-normal @ centroid)


def orient_up(plane: GroundPlane, head_positions: np.ndarray) -> GroundPlane:
    """The plane with its normal flipped, if needed, so most head positions are above it."""
    heads = _finite_rows(head_positions, "head_positions")
    return plane if np.median(plane.signed_distance(heads)) >= 0 else plane.flipped()


def gravity_aligned_world(plane: GroundPlane, head_positions: np.ndarray | None = None) -> Similarity:
    """The rigid transform ``T_ground_world``: the plane becomes ``z = 0`` with +z its normal.

    The rotation is the smallest one taking the normal to +z, and the origin only moves along
    the normal, so the old world's horizontal position and heading are kept.

    Args:
        plane: ground plane in the world.
        head_positions: (N, 3) wearers' head positions in the world; when given, the normal is
            first oriented so that (the median of) them lie above the ground.
    """
    if head_positions is not None:
        plane = orient_up(plane, head_positions)
    n = plane.normal / np.linalg.norm(plane.normal)
    z = np.array([0.0, 0.0, 1.0])
    if n @ z < -1 + 1e-12:  # antiparallel: align_vectors' choice of axis is arbitrary; pick x
        R = Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    else:
        R = Rotation.align_vectors(z[None], n[None])[0].as_matrix()
    # z' = (R x)_z = n @ x, so z' = n @ x + offset puts the plane at 0.
    return Similarity(1.0, R, np.array([0.0, 0.0, plane.offset]))


@dataclasses.dataclass(frozen=True)
class HeadHeightCheck:
    """Whether the wearers' heads sit at plausible heights above the fitted ground."""

    passed: bool
    heights: np.ndarray
    """(N,) signed height of each head position above the plane (NaN where missing)."""
    median_height: float
    message: str


def check_head_heights(
    plane: GroundPlane,
    head_positions: np.ndarray,
    min_height: float = 0.3,
    max_height: float = 2.5,
    names: list[str] | None = None,
) -> HeadHeightCheck:
    """Checks that every head position lies between ``min_height`` and ``max_height`` above the plane.

    The range is wide on purpose: EgoHumans wearers stand, run, jump (volleyball, basketball)
    or sit on the floor (lego), with Aria glasses at eye height. It catches a plane fitted to a
    wall (heights spread over metres, some negative), the ceiling (negative) or the wrong side.

    Args:
        plane: ground plane, normal up.
        head_positions: (N, 3) head (device) positions; rows with NaN are ignored.
        names: (N,) labels for the message (e.g. ``"aria01@00012"``).
    """
    heads = np.asarray(head_positions, dtype=float).reshape(-1, 3)
    heights = plane.signed_distance(heads)
    finite = np.isfinite(heights)
    if not finite.any():
        return HeadHeightCheck(False, heights, float("nan"), "no finite head positions to check")
    median = float(np.median(heights[finite]))
    bad = finite & ((heights < min_height) | (heights > max_height))
    if bad.any():
        labels = names if names is not None else [str(i) for i in range(len(heads))]
        worst = [f"{labels[i]}: {heights[i]:.2f} m" for i in np.flatnonzero(bad)[:5]]
        message = (
            f"{int(bad.sum())} of {int(finite.sum())} head positions are outside "
            f"[{min_height:g}, {max_height:g}] m above the ground (median {median:.2f} m), e.g. "
            + ", ".join(worst)
        )
        return HeadHeightCheck(False, heights, median, message)
    return HeadHeightCheck(
        True, heights, median, f"{int(finite.sum())} head positions {median:.2f} m (median) above ground"
    )


def _finite_rows(points: np.ndarray, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) == 0:
        raise GroundPlaneError(f"{what}: no finite positions")
    return pts
