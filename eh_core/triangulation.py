"""Robust multi-view triangulation of many points at once (RANSAC over views, DLT, Huber refinement).

``triangulate(points2d (C, N, 2), cameras, conf=None)`` returns one 3D point per column ``n``. Every
step is vectorised over the N points (frames x persons x joints flattened); Python loops run only
over the C cameras or over camera pairs. The steps:

1. **Rays.** Each observed (distorted) pixel becomes a unit ray through its camera model's
   ``unproject``. Around each ray we take an orthonormal tangent basis ``(u1, u2)`` and the 2x2
   Jacobian ``J`` of the camera's own ``model.project`` with respect to the tangent-plane
   coordinates (forward differences: three projections per observation, once). Together they give a per-observation
   *linearised projection* ``L`` (3x4): for a world point ``X``, ``q = L @ [X, 1]`` and
   ``q[:2] / q[2]`` is its pixel offset from the observed pixel, to first order, and ``q[2] > 0``
   says it lies in front of the ray. It is exact at zero offset, and within a small fraction of a
   pixel for offsets of tens of pixels (the distortion hardly changes over ~1 degree), so one
   array serves the RANSAC inlier test and the refinement without calling any camera model
   inside the loops, and it is valid beyond 90 degrees off-axis, where ``x/z, y/z`` break down.
2. **RANSAC over views.** Camera pairs (exhaustive up to ``max_pairs`` = C(20, 2) pairs, a seeded
   random sample of pairs beyond) propose a two-view point for every point seen by both views,
   scored with the MSAC cost ``sum_c min(e_c^2, tau^2)`` over all observed views (e: pixel
   error, tau: the inlier threshold). The first proposal of each point comes from its two most
   confident views. After that a pair is tried for a point only if neither of its views is in
   the point's current best consensus: a better consensus needs at least two views outside the
   current one (one more view alone is what the re-inliering of step 5 adds), so only such
   pairs can propose it. Points whose consensus changed get a second pass (at most three),
   since a pair skipped earlier may be disjoint from the new consensus. With 10 % outliers this
   leaves a few proposals per point instead of C(C, 2), which is what makes the search cheap.
3. **Confidence-weighted DLT** on the consensus views: the inhomogeneous linear least-squares
   point (Hartley & Zisserman 12.2 with ``X_4 = 1``) of the rows ``u_k^T [R | t]``, i.e. the
   normalized-coordinate DLT rows written in each ray's tangent basis; each row weighted by the
   2D confidence (as the official EgoHumans triangulator weights its DLT rows).
4. **Huber refinement**, batched Gauss-Newton / IRLS on the pixel residuals of step 1
   (``huber_delta_px``), with a step-halving safeguard. Residuals are pixels, through the
   linearised projection rather than a numerical Jacobian of the full model at every step: the
   same pixel metric (a camera's anisotropic, position-dependent focal length included), exact
   at zero residual, within ~1 % of the exact pixel error at tens of pixels, and no camera model
   call inside the iterations. Analytic Jacobian, a 3x3 solve per point.
5. **Re-inliering.** The exact pixel error through each camera's own (distorted) model,
   ``PosedCamera.world_to_pixel``, decides the final inliers (up to two rounds, refining again
   when they change); ``reprojection_error_px`` is its mean over the inlier views.

Points with fewer than ``min_views`` inlier views are invalid; their ``points3d`` are NaN.

**Noise.** A pixel is not worth the same in every view: a top-down 2D estimator errs in
proportion to the person's image size (COCO's OKS is built on it), so a camera 2 m from a person
errs 3x more pixels than one at 6 m, for the same error in metres. Given ``noise_px`` (C, N), each
observation's expected error, step 4 divides the rows of its linearised projection by it (the
residual in units of its own error, Huber scale ``huber_delta_sigmas``: the maximum-likelihood
point under Gaussian 2D noise of those scales), ``inlier_threshold_sigmas`` bounds each view's
inlier error by that many of its errors as well as by the pixel threshold (MSAC scores in the
same units), and ``uncertainty`` reports ``sqrt(trace(H^-1))``, the first-order 3D error of each
point from its inlier views' noise (H: the whitened Gauss-Newton matrix).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

# Default inlier threshold. The official EgoHumans code (rawalkhirodkar/egohumans,
# egohumans/lib/utils/triangulation.py, Triangulator.triangulate_ransac, with
# POSE3D.REPROJECTION_ERROR_EPSILON: 0.01 in egohumans/configs/*/*.yaml) tests
# 0.5 * ||x_obs - x_proj|| < 0.01 in undistorted normalized image coordinates: a 0.02 rad cone
# around each ray, i.e. 0.02 * focal length in pixels (~21 px on Shelf, f ~ 1,065 px; ~33 px on
# Panoptic HD, f ~ 1,630 px). The contract asks for a threshold in pixels through each camera's
# own model, so the default is the official angle at a 1,000 px focal length.
DEFAULT_INLIER_THRESHOLD_PX = 20.0
# Huber scale of the nonlinear refinement: about the 2D noise of a good top-down estimator on
# people a few hundred pixels tall (HRNet's joint error on Shelf is a few pixels), so inliers are
# fitted by least squares and the occasional bad inlier pulls linearly, not quadratically.
DEFAULT_HUBER_DELTA_PX = 3.0
# The same in units of each observation's expected error, when ``noise_px`` gives it.
DEFAULT_HUBER_DELTA_SIGMAS = 2.0
# Exhaustive RANSAC over camera pairs up to 20 cameras (190 pairs); beyond, this many are sampled.
MAX_EXHAUSTIVE_PAIRS = 190
_JACOBIAN_STEP_RAD = 1e-5
_RANSAC_PASSES = 3
_CONVERGED_STEP_M = 1e-6
_SINGULAR_RCOND = 1e-12


@dataclasses.dataclass(frozen=True)
class TriangulationResult:
    """What ``triangulate`` returns.

    points3d: (N, 3) world points, metres; NaN where not valid.
    valid: (N,) bool, at least ``min_views`` inlier views and a well-conditioned solution.
    inliers: (C, N) bool, views whose observation reprojects within the inlier threshold.
    reprojection_error_px: (N,) mean pixel error over the inlier views (own camera model); NaN
        where not valid.
    uncertainty: (N,) first-order error of each point, ``sqrt(trace(H^-1))`` of the refinement's
        Gauss-Newton matrix over its inlier views at the solution (confidence and Huber weights
        included): metres of 3D error when ``noise_px`` gave the views' expected errors, metres
        per pixel of 2D error otherwise; NaN where not valid.
    """

    points3d: np.ndarray
    valid: np.ndarray
    inliers: np.ndarray
    reprojection_error_px: np.ndarray
    uncertainty: np.ndarray


def triangulate(
    points2d: np.ndarray,
    cameras: Sequence[Any],
    conf: np.ndarray | None = None,
    method: str = "ransac",
    inlier_threshold_px: float = DEFAULT_INLIER_THRESHOLD_PX,
    min_views: int = 2,
    *,
    huber_delta_px: float = DEFAULT_HUBER_DELTA_PX,
    refine_iterations: int = 3,
    max_pairs: int = MAX_EXHAUSTIVE_PAIRS,
    seed: int = 0,
    chunk_size: int = 16384,
    noise_px: np.ndarray | None = None,
    huber_delta_sigmas: float = DEFAULT_HUBER_DELTA_SIGMAS,
    inlier_threshold_sigmas: float | None = None,
) -> TriangulationResult:
    """Triangulate N points seen by C cameras, robust to outlier views.

    points2d: (C, N, 2) observed (distorted) pixels, NaN where missing.
    cameras: C PosedCameras (``.model.unproject``, ``.world_to_pixel``, ``.T_cam_world``).
    conf: (C, N) 2D confidences in [0, 1], 0 = missing; None = all observed views weigh 1.
    method: "ransac" (RANSAC over views, then DLT + Huber refinement on the consensus) or "dlt"
        (every observed view, DLT + Huber refinement; no outlier rejection beyond Huber, and
        ``inliers`` are all observed views).
    inlier_threshold_px: reprojection error (pixels, own camera model) below which a view is an
        inlier.
    min_views: minimum number of inlier views for a valid point (>= 2).
    huber_delta_px: Huber scale of the refinement, pixels; ``refine_iterations`` Gauss-Newton steps.
    max_pairs: camera pairs tried exhaustively up to this many; sampled (``seed``) beyond.
    chunk_size: points processed at once (bounds memory at about C * chunk_size * 200 bytes).
    noise_px: (C, N) expected 2D error of each observation (pixels, per axis), e.g. a top-down
        estimator's, which grows with the person's box (``eh_core.skeleton.expected_keypoint_error_px``);
        None: every view alike. Given, the refinement (step 4) fits each residual in units of its
        own expected error, Huber scale ``huber_delta_sigmas``, instead of in pixels
        (``huber_delta_px``): a near view's pixels are worth less than a far view's (module doc,
        "Noise").
    inlier_threshold_sigmas: with ``noise_px``, a view is an inlier only if its error is also
        within this many of its expected errors (RANSAC scores in the same units); None: the
        pixel threshold alone.
    """
    points2d, conf = _check_inputs(points2d, cameras, conf, method, inlier_threshold_px, min_views)
    noise = _check_noise(noise_px, conf.shape)
    if inlier_threshold_sigmas is not None and not (noise is not None and inlier_threshold_sigmas > 0):
        raise ValueError("triangulate: inlier_threshold_sigmas needs noise_px and must be > 0, "
                         f"got {inlier_threshold_sigmas}")
    num_cameras, num_points = conf.shape
    poses = np.stack([_rigid_transform(cam, c) for c, cam in enumerate(cameras)])  # (C, 4, 4)
    pairs = _camera_pairs(num_cameras, max_pairs, seed) if method == "ransac" else None

    points3d = np.full((num_points, 3), np.nan)
    valid = np.zeros(num_points, bool)
    inliers = np.zeros((num_cameras, num_points), bool)
    error = np.full(num_points, np.nan)
    uncertainty = np.full(num_points, np.nan)
    # One BLAS thread: the products here are tiny ((n, 3) @ (3, 4), stacks of 3x3), where BLAS
    # threads only add overhead, and they would oversubscribe shared cores.
    with threadpool_limits(limits=1, user_api="blas"):
        for start in range(0, num_points, max(1, int(chunk_size))):
            sl = slice(start, min(start + int(chunk_size), num_points))
            views = _ViewSet.build(points2d[:, sl], conf[:, sl], cameras, poses,
                                   None if noise is None else noise[:, sl])
            delta = float(huber_delta_px) if noise is None else float(huber_delta_sigmas)
            gate = _Gate(float(inlier_threshold_px), inlier_threshold_sigmas, views)
            out = _triangulate_views(views, cameras, pairs, gate, int(min_views), delta, int(refine_iterations))
            points3d[sl], valid[sl], inliers[:, sl], error[sl], uncertainty[sl] = out
    return TriangulationResult(points3d, valid, inliers, error, uncertainty)


# --------------------------------------------------------------------------------------- inputs
def _check_inputs(points2d, cameras, conf, method, threshold, min_views):
    points2d = np.asarray(points2d, dtype=float)
    if points2d.ndim != 3 or points2d.shape[2] != 2:
        raise ValueError(f"triangulate: points2d must be (C, N, 2), got shape {points2d.shape}")
    num_cameras, num_points = points2d.shape[:2]
    if len(cameras) != num_cameras:
        raise ValueError(f"triangulate: {len(cameras)} cameras for points2d of {num_cameras} views")
    if conf is None:
        conf = np.ones((num_cameras, num_points))
    conf = np.asarray(conf, dtype=float)
    if conf.shape != (num_cameras, num_points):
        raise ValueError(f"triangulate: conf must be (C, N) = {(num_cameras, num_points)}, got {conf.shape}")
    if np.any(conf[np.isfinite(conf)] < 0):
        raise ValueError("triangulate: conf must be >= 0 (0 = missing)")
    if method not in ("ransac", "dlt"):
        raise ValueError(f"triangulate: method must be 'ransac' or 'dlt', got {method!r}")
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"triangulate: inlier_threshold_px must be > 0, got {threshold}")
    if int(min_views) < 2:
        raise ValueError(f"triangulate: min_views must be >= 2, got {min_views}")
    observed = np.isfinite(points2d).all(axis=2) & np.isfinite(conf) & (conf > 0)
    return points2d, np.where(observed, conf, 0.0)


def _check_noise(noise_px, shape) -> np.ndarray | None:
    if noise_px is None:
        return None
    noise = np.asarray(noise_px, dtype=float)
    if noise.shape != shape:
        raise ValueError(f"triangulate: noise_px must be (C, N) = {shape}, got {noise.shape}")
    # Unobserved entries may hold anything (NaN); observed ones need a positive finite error.
    return np.where(np.isfinite(noise) & (noise > 0), noise, np.nan)


def _rigid_transform(camera, index: int) -> np.ndarray:
    T = np.asarray(camera.T_cam_world, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"triangulate: camera {index} has no finite 4x4 T_cam_world")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise ValueError(f"triangulate: camera {index} T_cam_world rotation is not orthonormal")
    return T


def _camera_pairs(num_cameras: int, max_pairs: int, seed: int) -> np.ndarray:
    """(K, 2) camera index pairs: all of them, or a seeded sample of ``max_pairs`` beyond that."""
    pairs = np.array(list(itertools.combinations(range(num_cameras), 2)), dtype=int).reshape(-1, 2)
    if len(pairs) > max_pairs > 0:
        pick = np.random.default_rng(seed).choice(len(pairs), size=max_pairs, replace=False)
        pairs = pairs[np.sort(pick)]
    return pairs


# --------------------------------------------------------------------------------------- views
@dataclasses.dataclass
class _ViewSet:
    """Per-observation geometry of one chunk of n points, point-major (the RANSAC loop gathers
    whole rows of points).

    observed: (n, C) bool; weight: (n, C) 2D confidence (0 where not observed);
    noise: (n, C) expected 2D error (pixels) of each observation, 1 where none was given: the
    refinement's residuals are divided by it;
    pixels: (n, C, 2) observed pixels; direction: (n, C, 3) unit rays, world frame;
    centre: (C, 3) camera centres, world; linear: (n, C, 3, 4) linearised projections (module
    doc); linear32: the same as (n, 3C, 4) float32, for the inlier test only (7 digits are ample
    for a pixel threshold and halve the memory traffic of the hottest loop).
    """

    observed: np.ndarray
    weight: np.ndarray
    noise: np.ndarray
    pixels: np.ndarray
    direction: np.ndarray
    centre: np.ndarray
    linear: np.ndarray
    linear32: np.ndarray

    @classmethod
    def build(cls, pixels, conf, cameras, poses, noise=None) -> _ViewSet:
        """pixels: (C, n, 2), conf: (C, n) (0 = missing), poses: (C, 4, 4) T_cam_world,
        noise: (C, n) expected errors in pixels or None (an observation without a finite
        positive one is dropped)."""
        num_cameras, n = conf.shape
        observed = conf > 0  # (C, n) while filling, camera-major: contiguous writes
        if noise is not None:
            observed &= np.isfinite(noise)
        direction = np.zeros((num_cameras, n, 3))
        linear = np.zeros((num_cameras, n, 3, 4))
        for c, cam in enumerate(cameras):
            idx = np.flatnonzero(observed[c])
            if idx.size == 0:
                continue
            rays = np.asarray(cam.model.unproject(pixels[c, idx]), dtype=float).reshape(-1, 3)
            P = poses[c, :3, :]  # [R | t], world -> camera
            rows = _linearised_projection(cam.model, rays, P)  # (k, 3, 4)
            good = np.isfinite(rows).all((1, 2))
            if not good.all():
                observed[c, idx[~good]] = False
                idx, rays, rows = idx[good], rays[good], rows[good]
            linear[c, idx] = rows
            direction[c, idx] = rays @ P[:, :3]  # R^T d: the ray in the world frame
        centre = -np.einsum("cji,cj->ci", poses[:, :3, :3], poses[:, :3, 3])
        observed = np.ascontiguousarray(observed.T)
        weight = np.where(observed, conf.T, 0.0)
        noise = np.ones((n, num_cameras)) if noise is None else np.where(observed, noise.T, 1.0)
        linear = np.ascontiguousarray(np.swapaxes(linear, 0, 1))
        direction = np.ascontiguousarray(np.swapaxes(direction, 0, 1))
        linear32 = linear.reshape(n, 3 * num_cameras, 4).astype(np.float32)
        pixels = np.ascontiguousarray(np.swapaxes(pixels, 0, 1))
        return cls(observed, weight, noise, pixels, direction, centre, linear, linear32)

    def subset(self, idx: np.ndarray) -> _ViewSet:
        return _ViewSet(
            self.observed[idx], self.weight[idx], self.noise[idx], self.pixels[idx], self.direction[idx],
            self.centre, self.linear[idx], self.linear32[idx],
        )


def _linearised_projection(model, rays, P) -> np.ndarray:
    """(k, 3, 4) linearised projections ``L`` (module doc) of unit camera-frame rays (k, 3).

    Rows 0-1: ``J [u1; u2] [R | t]`` with (u1, u2) an orthonormal basis perpendicular to the ray
    and J (2x2) the derivative of the camera's own ``model.project`` along them, by forward
    differences (backward where the forward step leaves the model's field of view); row 2:
    ``d^T [R | t]``. NaN rows where the ray or its Jacobian is not finite."""
    helper = np.zeros_like(rays)
    use_x = np.abs(rays[:, 0]) < 0.9
    helper[use_x, 0] = 1.0
    helper[~use_x, 1] = 1.0
    u1 = np.cross(rays, helper)
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(rays, u1)
    h = _JACOBIAN_STEP_RAD
    base = model.project(rays)
    cols = []
    for u in (u1, u2):
        col = (model.project(rays + h * u) - base) / h
        redo = np.flatnonzero(~np.isfinite(col).all(1))
        if redo.size:
            col[redo] = (base[redo] - model.project(rays[redo] - h * u[redo])) / h
        cols.append(col)  # (k, 2): d pixel / d u
    u1P, u2P = u1 @ P, u2 @ P  # (k, 4)
    rows = np.empty((len(rays), 3, 4))
    rows[:, 0] = cols[0][:, 0:1] * u1P + cols[1][:, 0:1] * u2P
    rows[:, 1] = cols[0][:, 1:2] * u1P + cols[1][:, 1:2] * u2P
    rows[:, 2] = rays @ P
    return rows


# --------------------------------------------------------------------------------------- solvers
def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve (n, 3, 3) @ x = (n, 3) for symmetric A by the adjugate; NaN rows where A is singular.

    Written out because np.linalg.solve raises on the first singular matrix of a batch, and a
    3x3 adjugate is also several times faster on many tiny systems."""
    c0, c1, c2 = A[:, :, 0], A[:, :, 1], A[:, :, 2]
    adj = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)  # rows
    det = (c0 * adj[:, 0]).sum(1)
    scale = np.linalg.norm(c0, axis=1) * np.linalg.norm(c1, axis=1) * np.linalg.norm(c2, axis=1)
    ok = np.abs(det) > _SINGULAR_RCOND * scale
    x = (adj @ b[:, :, None])[:, :, 0] / np.where(ok, det, 1.0)[:, None]
    x[~ok] = np.nan
    return x


def _linear_point(direction, centre, w2) -> np.ndarray:
    """Weighted linear least-squares point of the rays of each point.

    direction: (n, C, 3) unit world rays; centre: (C, 3); w2: (n, C) squared weights (0 = unused).
    Minimises sum_c w2 ||(I - e e^T)(X - o_c)||^2, which is the inhomogeneous DLT of the
    tangent-basis rows u^T [R | t] (since u1 u1^T + u2 u2^T = I - d d^T). Returns (n, 3), NaN
    where degenerate (fewer than two distinct rays)."""
    we = w2[..., None] * direction  # (n, C, 3)
    A = np.eye(3) * w2.sum(1)[:, None, None] - np.swapaxes(we, 1, 2) @ direction
    along = (direction * centre).sum(2)  # e . o, (n, C)
    rhs = w2 @ centre - (we * along[..., None]).sum(1)
    return _solve3(A, rhs)


def _two_view_point(e1, o1, w1, e2, o2, w2) -> np.ndarray:
    """Closed form of ``_linear_point`` for two rays, all (k, 3) / (k,): the point on the common
    perpendicular of the rays, at the weighted position between its feet. NaN for parallel rays."""
    b = (e1 * e2).sum(1)
    d = o2 - o1
    d1, d2 = (d * e1).sum(1), (d * e2).sum(1)
    denom = 1.0 - b * b
    ok = denom > 1e-12
    denom = np.where(ok, denom, 1.0)
    s = (d1 - b * d2) / denom
    u = (b * d1 - d2) / denom
    p1 = o1 + s[:, None] * e1
    p2 = o2 + u[:, None] * e2
    a1, a2 = w1**2, w2**2
    X = (a1[:, None] * p1 + a2[:, None] * p2) / (a1 + a2)[:, None]
    X[~ok] = np.nan
    return X


class _Gate:
    """The inlier test: error < ``px`` pixels, and where ``sigmas`` is given also < ``sigmas`` times
    the observation's expected error. ``tau2``: the squared per-observation threshold (n, C)
    float32 for the RANSAC loop, or None for the pixel threshold alone (its scalar path)."""

    def __init__(self, px: float, sigmas: float | None, views: _ViewSet) -> None:
        self.px = px
        self.limit = px if sigmas is None else np.minimum(px, sigmas * views.noise)
        self.tau2 = None if sigmas is None else (self.limit**2).astype(np.float32)

    def inliers(self, error: np.ndarray) -> np.ndarray:
        return error < self.limit


# --------------------------------------------------------------------------------------- pipeline
def _triangulate_views(views, cameras, pairs, gate, min_views, huber_delta, iterations):
    if pairs is None:
        use = views.observed.copy()
    else:
        use = _ransac_consensus(views, pairs, gate)
    X = _linear_point(views.direction, views.centre, np.where(use, views.weight, 0.0) ** 2)
    X = _huber_refine(views, X, use, huber_delta, iterations)
    error = _exact_errors(cameras, views, X)
    if pairs is not None:
        for _ in range(2):  # re-inlier with the exact error; refine again where the set changed
            new_use = views.observed & gate.inliers(error)
            changed = np.flatnonzero((new_use != use).any(1) & (new_use.sum(1) >= 2))
            use = new_use
            if changed.size == 0:
                break
            sub = views.subset(changed)
            X[changed] = _huber_refine(sub, X[changed], use[changed], huber_delta, iterations)
            error[changed] = _exact_errors(cameras, sub, X[changed])
        use = views.observed & gate.inliers(error)
    count = use.sum(1)
    valid = (count >= min_views) & np.isfinite(X).all(1)
    mean_error = np.where(use, error, 0.0).sum(1) / np.maximum(count, 1)
    X[~valid] = np.nan
    mean_error[~valid] = np.nan
    uncertainty = _uncertainty(views, X, use, huber_delta)
    return X, valid, (use & valid[:, None]).T, mean_error, uncertainty


def _ransac_consensus(views: _ViewSet, pairs: np.ndarray, gate: _Gate) -> np.ndarray:
    """(n, C) bool: for each point the inlier views of its lowest-MSAC-cost two-view proposal
    (per-observation thresholds: each capped term in units of its own threshold)."""
    observed = views.observed
    n, num_cameras = observed.shape
    best_cost = np.full(n, np.inf)
    best = np.zeros((n, num_cameras), bool)
    improved = np.zeros(n, bool)
    tau2_32 = np.float32(gate.px**2)

    def propose(idx, cam_i, cam_j):  # cam_i, cam_j: scalars or (k,) per-point camera indices
        X = _two_view_point(
            views.direction[idx, cam_i], views.centre[cam_i], views.weight[idx, cam_i],
            views.direction[idx, cam_j], views.centre[cam_j], views.weight[idx, cam_j],
        )
        finite = np.isfinite(X).all(1)
        Xh = np.ones((idx.size, 4, 1), np.float32)
        Xh[:, :3, 0] = np.where(finite[:, None], X, 0.0)
        q = (views.linear32[idx] @ Xh).reshape(idx.size, num_cameras, 3)
        depth = q[..., 2]
        err2 = (q[..., 0] ** 2 + q[..., 1] ** 2) / np.where(depth > 0, depth, 1.0) ** 2
        obs = observed[idx]
        if gate.tau2 is None:
            inl = obs & (depth > 0) & (err2 < tau2_32) & finite[:, None]
            cost = (np.where(inl, err2, tau2_32) * obs).sum(1, dtype=np.float64)  # MSAC
        else:
            tau2 = gate.tau2[idx]
            inl = obs & (depth > 0) & (err2 < tau2) & finite[:, None]
            cost = (np.where(inl, err2 / tau2, 1.0) * obs).sum(1, dtype=np.float64)
        cost[~finite] = np.inf
        better = cost < best_cost[idx]
        upd = idx[better]
        best_cost[upd] = cost[better]
        best[upd] = inl[better]
        improved[upd] = True

    # First proposal per point: its two most confident views.
    active = observed.sum(1) >= 2
    if active.any():
        first = np.flatnonzero(active)
        order = np.argsort(-views.weight[first], axis=1, kind="stable")
        propose(first, order[:, 0], order[:, 1])
    # Then every pair disjoint from the point's current consensus; again for points whose
    # consensus changed, since a pair skipped earlier may be disjoint from the new one.
    for _ in range(_RANSAC_PASSES):
        improved[:] = False
        for i, j in pairs:
            idx = np.flatnonzero(active & observed[:, i] & observed[:, j] & ~best[:, i] & ~best[:, j])
            if idx.size:
                propose(idx, i, j)
        active = improved.copy()
        if not active.any():
            break
    return best


def _huber_refine(views: _ViewSet, X, use, delta, iterations) -> np.ndarray:
    """Batched Gauss-Newton / IRLS on Huber-weighted pixel residuals of the ``use`` views.

    X: (n, 3) start; use: (n, C) bool. Residuals are the linearised pixel offsets (module doc),
    weighted by the 2D confidence. A step that raises a point's robust cost is halved once, then
    dropped for that point; points stop once their step is below _CONVERGED_STEP_M. Works on
    component-major copies (3, 4, n, C) of the linearised projections: elementwise products over
    (n, C) planes are several times faster in numpy than stacks of tiny matrix products."""
    X = X.copy()
    idx, lin, w2 = _refinement_problem(views, X, use)
    state = _robust_cost(lin, w2, X[idx], delta)
    for _ in range(max(0, iterations)):
        if idx.size == 0:
            break
        x = X[idx]
        step = _gauss_newton_step(lin, w2, state, delta)
        new_x = x + step
        new_state = _robust_cost(lin, w2, new_x, delta)
        worse = new_state[0] > state[0] * (1 + 1e-9) + 1e-12  # tolerance: rounding, not a rise
        if worse.any():
            new_x[worse] = x[worse] + 0.5 * step[worse]
            new_state = _robust_cost(lin, w2, new_x, delta)
            still = new_state[0] > state[0] * (1 + 1e-9) + 1e-12
            if still.any():
                new_x[still] = x[still]
                step[still] = 0.0
                new_state = _robust_cost(lin, w2, new_x, delta)
        X[idx] = new_x
        moving = np.abs(step).max(1) > _CONVERGED_STEP_M
        if not moving.all():
            idx, lin, w2 = idx[moving], lin[:, :, moving], w2[moving]
            cost, offsets, depth, r = new_state
            new_state = (cost[moving], offsets[:, moving], depth[moving], r[moving])
        state = new_state
    return X


def _refinement_problem(views: _ViewSet, X, use) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(idx, lin (3, 4, k, C), w2 (k, C)) of the k points with a finite X and >= 2 ``use`` views:
    their component-major linearised projections, rows 0-1 over the expected error (offsets and
    the Huber scale in units of it; the depth row untouched, so the front test and the offsets'
    ratio form still hold), and their squared confidence weights on the ``use`` views."""
    idx = np.flatnonzero(np.isfinite(X).all(1) & (use.sum(1) >= 2))
    lin = np.ascontiguousarray(np.moveaxis(views.linear[idx], (2, 3), (0, 1)))
    lin[:2] /= views.noise[idx]
    return idx, lin, np.where(use[idx], views.weight[idx], 0.0) ** 2


def _robust_cost(lin, w2, X, delta):
    """Huber cost (n,) of points X (n, 3), with offsets (2, n, C), q2 (n, C) and |offset| (n, C).

    lin: (3, 4, n, C) component-major linearised projections; w2: (n, C) squared weights."""
    x0, x1, x2 = X[:, 0:1], X[:, 1:2], X[:, 2:3]
    q = [lin[i, 0] * x0 + lin[i, 1] * x1 + lin[i, 2] * x2 + lin[i, 3] for i in range(3)]
    depth = q[2]
    front = depth > 0
    inv = 1.0 / np.where(front, depth, 1.0)
    offsets = np.stack([q[0] * inv, q[1] * inv])
    r = np.sqrt(offsets[0] ** 2 + offsets[1] ** 2)
    rho = np.where(r <= delta, 0.5 * r**2, delta * (r - 0.5 * delta))
    rho = np.where(front, rho, 1e6 * delta**2)  # behind a used camera: heavy penalty
    return (w2 * rho).sum(1), offsets, depth, r


def _gauss_newton_step(lin, w2, state, delta) -> np.ndarray:
    """(n, 3) IRLS Gauss-Newton step for the Huber cost; 0 where the normal matrix is singular."""
    H, g = _normal_equations(lin, w2, state, delta)
    step = -_solve3(H, g)
    step[~np.isfinite(step).all(1)] = 0.0
    return step


def _normal_equations(lin, w2, state, delta) -> tuple[np.ndarray, np.ndarray]:
    """IRLS Gauss-Newton matrix (n, 3, 3) and gradient (n, 3) of the Huber cost at ``state``
    (``_robust_cost``'s); the weights are w2 x Huber x in front of the camera.

    d offset_i / dX_j = (L[i, j] - offset_i L[2, j]) / q2, for i in (0, 1), j in (0, 1, 2)."""
    _, offsets, depth, r = state
    front = depth > 0
    inv = 1.0 / np.where(front, depth, 1.0)
    omega = w2 * np.where(r <= delta, 1.0, delta / np.maximum(r, 1e-300)) * front
    jac = [[(lin[i, j] - offsets[i] * lin[2, j]) * inv for j in range(3)] for i in range(2)]
    n = omega.shape[0]
    H = np.empty((n, 3, 3))
    g = np.empty((n, 3))
    for j in range(3):
        wj0, wj1 = omega * jac[0][j], omega * jac[1][j]
        g[:, j] = (wj0 * offsets[0] + wj1 * offsets[1]).sum(1)
        for k in range(j, 3):
            H[:, j, k] = H[:, k, j] = (wj0 * jac[0][k] + wj1 * jac[1][k]).sum(1)
    return H, g


def _uncertainty(views: _ViewSet, X, use, delta) -> np.ndarray:
    """(n,) sqrt(trace(H^-1)) at X over the ``use`` views (``TriangulationResult.uncertainty``)."""
    out = np.full(len(X), np.nan)
    idx, lin, w2 = _refinement_problem(views, X, use)
    if idx.size == 0:
        return out
    H, _ = _normal_equations(lin, w2, _robust_cost(lin, w2, X[idx], delta), delta)
    eye = np.broadcast_to(np.eye(3), H.shape)
    inverse = np.stack([_solve3(H, eye[:, :, k]) for k in range(3)], axis=2)  # (n, 3, 3)
    trace = np.trace(inverse, axis1=1, axis2=2)
    out[idx] = np.sqrt(np.where(trace > 0, trace, np.nan))
    return out


def _exact_errors(cameras, views: _ViewSet, X) -> np.ndarray:
    """(n, C) pixel distance between each observation and X projected through the camera's own
    model (``world_to_pixel``); inf where unobserved, not finite, or not projectable."""
    n, num_cameras = views.observed.shape
    error = np.full((n, num_cameras), np.inf)
    finite = np.isfinite(X).all(1)
    for c, cam in enumerate(cameras):
        idx = np.flatnonzero(views.observed[:, c] & finite)
        if idx.size == 0:
            continue
        with np.errstate(invalid="ignore"):
            projected = np.asarray(cam.world_to_pixel(X[idx]), dtype=float).reshape(-1, 2)
        e = np.linalg.norm(projected - views.pixels[idx, c], axis=1)
        error[idx, c] = np.where(np.isfinite(e), e, np.inf)
    return error
