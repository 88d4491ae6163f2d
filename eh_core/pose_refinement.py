"""Refinement of one person's triangulated 3D poses over a whole clip (EgoHumans eq. 1).

``refine_track(poses (T, J, 3))`` minimises, over every joint of every frame and one length per
limb, ::

    E = w_i mean_{observed t, j, xyz} rho(X - X_obs)             (regularisation / data)
      + w_l mean_{t, limb} (|X_a(t) - X_b(t)| - l_limb)^2         (constant limb length)
      + w_s mean_{left/right pairs} (l_left - l_right)^2            (symmetry)
      + w_t mean_{t, j, xyz} (dt_ref^k D^k X(t) / dt^k)^2         (temporal smoothness)

as one sparse nonlinear least-squares problem per track, not a loop over frames: an analytic
sparse Jacobian, Levenberg-Marquardt on the robustly reweighted (IRLS) Gauss-Newton normal
equations, each solved exactly by a banded Cholesky (``_minimise`` says why not
``scipy.optimize.least_squares``). ``rho`` is soft-L1 with
scale ``robust_scale_m`` on the data term only, so joints that RANSAC let through far from the
body pull linearly, not quadratically, and the other terms can overrule them. Missing joints
(NaN) have no data term: the temporal and limb terms fill the gap (the start is a linear
interpolation, then a 5-frame running median). Every term is a mean over its residuals, so the weights do not depend on the clip length.
``D^k X / dt^k`` is the k-th time derivative by finite differences, in metres per second^k:
k = 2 (acceleration, the default) or k = 1 (velocity, the official code's choice). Over a gap,
k = 1 fills in straight lines at constant speed between the last and next observation, k = 2 a
smooth curve that keeps the motion's velocity; on the synthetic walk k = 2 lowers MPJPE from 20
to 13 mm and the error inside gaps from 44 to 31 mm (``benchmarks/pose_refinement.py``).

Units of the temporal term: ``w_t mean |dt_ref^k D^k X / dt^k|^2`` with the reference interval
``dt_ref = TEMPORAL_REFERENCE_INTERVAL_S = 0.05 s`` (EgoHumans' 20 fps): a derivative per second,
times a fixed time unit, so ``w_t`` stays dimensionless like the other weights and equals the
former per-frame weight at 20 fps (in SI the weight is ``w_t dt_ref^2k`` s^2k). Both the data and
the temporal term are means over frames, so the same motion sampled at any frame rate has about
the same optimum (``tests/core/test_pose_refinement.py``); a per-frame difference would instead smooth
(fps / 20)^2k times less at a higher rate.

Why a velocity term with a large weight goes badly wrong on fast motion (``temporal_order=1``,
``temporal=10``: tagging_s01 13.1 cm against 4.2 cm unrefined, docs/poses-3d.md): not the
solver (it converges, to a lower cost than the ground truth's, and 300 iterations give the same
result), but the model. A velocity term penalises the motion itself, not only its jitter: at the
truth of a 2-5 m/s runner it is ~30 times the data term, so the optimum slows every joint down;
and beyond ``robust_scale_m`` the soft-L1 data term pulls back only linearly, so the residuals
that the smoothing itself creates are treated like outliers and the lag grows further (13 cm with
soft-L1, 7 cm with a quadratic data term). An acceleration term is zero on constant-velocity
motion and does not have this failure.

Limb lengths are free variables, one per limb and track, started at the median over the clip:
the limb term then asks only that each length stay constant, while data and symmetry decide its
value, and a length biased by triangulation outliers is not baked in as a target.

Defaults of ``RefinementWeights``: the official code (rawalkhirodkar/egohumans,
``egohumans/lib/models/fit_pose3d.py`` with ``FIT_POSE3D`` in ``egohumans/configs/*/*.yaml``)
uses weight 1 for all four terms, with the same mean-of-squares data and first-difference
temporal terms as here, but L1 limb and symmetry terms minimised by L-BFGS. Squared terms need
larger weights to bite at the centimetre scale, and the acceleration term needs a larger weight
than a velocity term, so ``limb``, ``symmetry`` and ``temporal`` were tuned on a synthetic 30 fps
walking skeleton (``eh_core.synth.skeleton_track.walking_skeleton``) with 1.5 cm noise, 5 % outliers of
20-50 cm and 8 % of joint-frames missing in 3-20 frame gaps (``benchmarks/pose_refinement.py``):
see the field docs. ``regularisation`` keeps the official 1 (only ratios of weights matter).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_solve_banded, cholesky_banded
from scipy.ndimage import median_filter
from threadpoolctl import threadpool_limits

from eh_core.skeleton import LIMB_JOINTS, SYMMETRIC_LIMB_PAIRS


@dataclasses.dataclass(frozen=True)
class RefinementWeights:
    """Weights of the four terms of eq. 1 (all dimensionless: each term is a mean, metres^2).

    limb: constant limb length over time. Tuned (module doc): at 100 limb lengths vary by
        ~0.1 % over the clip (10 by ~1 %) while MPJPE is unchanged.
    symmetry: equal left and right limb lengths. Tuned: at 10 left and right differ by ~0.2 mm.
    temporal: smoothness of order ``temporal_order``, on the k-th time derivative in units of
        ``TEMPORAL_REFERENCE_INTERVAL_S`` (0.05 s), so independent of the clip's frame rate and
        equal to a per-frame weight at 20 fps (module doc). Default 0.5 for k = 2, chosen on the
        sample clips (20 fps, running and lunging; grid in docs/poses-3d.md,
        `benchmarks/refinement_weights.py`) under the noise-aware triangulation, whose joints
        need less smoothing: the mean of the two clips is 2.29 cm at 0.5, 2.33 at 0.3 and at 1
        (tagging_s01 prefers 0.3-0.5, fencing_s02 1). Before it, with the pixel triangulation, 1
        was best (tagging_s01 4.20 -> 2.89 cm, 4.79 at 10: over-smooths fast limbs). The slower
        30 fps walking skeleton prefers 10 per 30 fps frame, i.e. 10 (20/30)^4 = 1.98 here. The
        official k = 1 uses 1 per frame (at 20 fps: 1).
    regularisation: data term tying the result to the triangulated joints. Official value 1.
    """

    limb: float = 100.0
    symmetry: float = 10.0
    temporal: float = 0.5
    regularisation: float = 1.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"RefinementWeights.{field.name} must be finite and >= 0, got {value}")


# The time unit of the temporal term's derivatives: one frame of EgoHumans' 20 fps streams, so the
# weights tuned per frame on the 20 fps sample clips keep their values (module doc).
TEMPORAL_REFERENCE_INTERVAL_S = 0.05
# Soft-L1 scale of the data term: RANSAC-triangulated joints are typically within 1-3 cm of the
# truth (docs/poses-3d.md); beyond ~5 cm a joint is more likely a mistake than noise.
DEFAULT_ROBUST_SCALE_M = 0.05
# Converged when no coordinate moves more than 10 micrometres, or the cost falls by less than
# one part in 10^5 (IRLS converges linearly; both are far below the centimetre-scale errors).
_STEP_TOLERANCE_M = 1e-5
_COST_TOLERANCE = 1e-5


@dataclasses.dataclass(frozen=True)
class RefinementResult:
    """poses: (T, J, 3) refined joints (NaN only for joints never observed in the track);
    limb_lengths: (L,) fitted length per limb (NaN for limbs touching such a joint);
    terms: final value of each weighted term of E; success / message / num_evaluations: the
    solver's report (num_evaluations: Levenberg-Marquardt iterations, one Jacobian each)."""

    poses: np.ndarray
    limb_lengths: np.ndarray
    terms: dict
    success: bool
    message: str
    num_evaluations: int


def refine_track(
    poses: np.ndarray,
    weights: RefinementWeights = RefinementWeights(),
    confidence: np.ndarray | None = None,
    *,
    fps: float,
    limbs: np.ndarray = LIMB_JOINTS,
    symmetric_pairs: np.ndarray = SYMMETRIC_LIMB_PAIRS,
    robust_scale_m: float = DEFAULT_ROBUST_SCALE_M,
    temporal_order: int = 2,
    max_iterations: int = 30,
) -> RefinementResult:
    """Refine one person's (T, J, 3) triangulated poses (metres, NaN = missing) over the clip.

    confidence: (T, J) weight of each observed joint in the data term (e.g. from the number of
        inlier views), default 1; 0 drops the observation.
    fps: the track's frame rate (Hz): frames are 1 / fps seconds apart (temporal term, module doc).
    limbs: (L, 2) joint indices; symmetric_pairs: (S, 2) indices into ``limbs`` (left, right).
    robust_scale_m: soft-L1 scale of the data term, metres.
    temporal_order: 2 (acceleration, default) or 1 (velocity, as the official code).
    max_iterations: Levenberg-Marquardt iterations at most (typically 5-10 are used).
    """
    poses, confidence, limbs, symmetric_pairs = _check_inputs(
        poses, confidence, limbs, symmetric_pairs, robust_scale_m
    )
    _check_settings("refine_track", temporal_order, fps)
    if not (np.isfinite(poses).all(2) & (confidence > 0)).any():
        return RefinementResult(
            np.full(poses.shape, np.nan), np.full(len(limbs), np.nan), {}, True, "no observations", 0
        )
    problem = _Problem(poses, weights, confidence, limbs, symmetric_pairs, robust_scale_m, temporal_order, fps)
    # One BLAS thread: on 50-100 wide bands threads cost more than they gain, and on shared
    # cores they oversubscribe (measured: one factorisation 1.2 s threaded vs 0.045 s single).
    with threadpool_limits(limits=1, user_api="blas"):
        x, success, message, iterations = _minimise(problem, max_iterations)
    refined, lengths = problem.unpack(x)
    return RefinementResult(refined, lengths, problem.terms(x), success, message, iterations)


def objective_terms(
    poses: np.ndarray,
    candidate: np.ndarray,
    weights: RefinementWeights = RefinementWeights(),
    confidence: np.ndarray | None = None,
    *,
    fps: float,
    limbs: np.ndarray = LIMB_JOINTS,
    symmetric_pairs: np.ndarray = SYMMETRIC_LIMB_PAIRS,
    robust_scale_m: float = DEFAULT_ROBUST_SCALE_M,
    temporal_order: int = 2,
) -> dict:
    """The weighted terms of E (keys as ``RefinementResult.terms``, plus ``total``) that
    ``refine_track(poses, ...)`` would assign to the (T, J, 3) ``candidate`` poses, with each limb's
    length the candidate's median: to compare a result with another track (e.g. the ground truth)
    under the same objective. ``candidate`` must be finite on every joint ``poses`` observes."""
    poses, confidence, limbs, symmetric_pairs = _check_inputs(
        poses, confidence, limbs, symmetric_pairs, robust_scale_m
    )
    _check_settings("objective_terms", temporal_order, fps)
    candidate = np.asarray(candidate, dtype=float)
    if candidate.shape != poses.shape:
        raise ValueError(f"objective_terms: candidate must have the poses' shape {poses.shape}, got {candidate.shape}")
    problem = _Problem(poses, weights, confidence, limbs, symmetric_pairs, robust_scale_m, temporal_order, fps)
    X = candidate[:, problem.active]
    if not np.isfinite(X).all():
        raise ValueError("objective_terms: candidate has NaN on joints the poses observe")
    ends = limbs[problem.limb_ids]
    lengths = np.median(np.linalg.norm(candidate[:, ends[:, 0]] - candidate[:, ends[:, 1]], axis=2), axis=0)
    terms = problem.terms(np.concatenate([X.reshape(-1), lengths]))
    return {**terms, "total": float(sum(terms.values()))}


def _minimise(problem: _Problem, max_iterations: int) -> tuple[np.ndarray, bool, str, int]:
    """Levenberg-Marquardt on the IRLS (soft-L1) reweighted Gauss-Newton normal equations.

    Why not ``scipy.optimize.least_squares``: with a sparse Jacobian it solves each trust-region
    step iteratively (LSMR), and this problem is ill-conditioned (smoothing over gaps, stiff
    limb terms): 30-110 s and no convergence in 100 evaluations for 600 frames. The normal
    matrix here is banded (frames couple only to neighbours) plus one dense block row for the
    limb lengths, so each step is an exact banded Cholesky with a Schur complement
    (``_solve_arrow``), 0.1-0.3 s for 600 frames on one core. Same residuals, Jacobian and
    robust loss; the soft-L1 enters as IRLS weights rho'(r^2) on the data rows."""
    x = problem.x0.copy()
    cost = problem.cost(x)
    damping = 1e-6
    for iteration in range(1, max_iterations + 1):
        r = problem.residuals(x)
        J = problem.jacobian(x)
        w = problem.irls_weights(r)
        Jw = J.multiply(w[:, None]).tocsr()
        A = (Jw.T @ J).tocsr()
        g = J.T @ (w * r)
        diag = A.diagonal()
        floor = 1e-9 * max(diag.mean(), 1e-300)
        for _ in range(12):
            try:
                step = -_solve_arrow(A, g, problem.num_joint_vars, problem.bandwidth,
                                     damping * (diag + floor))
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            new_cost = problem.cost(x + step)
            if new_cost <= cost:
                break
            damping *= 10.0
        else:
            return x, True, "no further decrease of the cost", iteration
        x = x + step
        decrease = cost - new_cost
        cost = new_cost
        damping = max(damping / 10.0, 1e-12)
        if np.abs(step).max() < _STEP_TOLERANCE_M or decrease <= _COST_TOLERANCE * cost:
            return x, True, "converged", iteration
    return x, False, f"stopped after {max_iterations} iterations", max_iterations


def _solve_arrow(A: sp.csr_matrix, g: np.ndarray, n: int, bandwidth: int, damping: np.ndarray) -> np.ndarray:
    """Solve (A + diag(damping)) x = g for symmetric positive definite A whose leading n x n block
    is banded (half-bandwidth ``bandwidth``) and whose last rows/columns (the limb lengths) are
    dense: banded Cholesky of the block, Schur complement for the rest."""
    coo = A.tocoo()
    band = (coo.row <= coo.col) & (coo.col < n)
    ab = np.zeros((bandwidth + 1, n))  # LAPACK upper banded storage: ab[u + i - j, j] = B[i, j]
    ab[bandwidth + coo.row[band] - coo.col[band], coo.col[band]] = coo.data[band]
    ab[bandwidth] += damping[:n]
    factor = cholesky_banded(ab, lower=False)
    if A.shape[0] == n:
        return cho_solve_banded((factor, False), g)
    C = A[:n, n:].toarray()
    D = A[n:, n:].toarray() + np.diag(damping[n:])
    BC = cho_solve_banded((factor, False), np.column_stack([C, g[:n]]))
    schur = D - C.T @ BC[:, :-1]
    y = np.linalg.solve(schur, g[n:] - C.T @ BC[:, -1])
    return np.concatenate([BC[:, -1] - BC[:, :-1] @ y, y])


class _Problem:
    """The least-squares problem of one track.

    Variables: X of the joints observed at least once in the track, (T, Ja, 3) flattened, then
    one length per limb between two such joints (La,). Residual rows, in order: data (3 per
    observed joint-frame), limb (T * La), symmetry (S), temporal (3 (T - k) Ja)."""

    def __init__(self, poses, weights, confidence, limbs, pairs, robust_scale, temporal_order, fps):
        T, J = poses.shape[:2]
        observed = np.isfinite(poses).all(2) & (np.nan_to_num(confidence) > 0)
        self.shape = (T, J)
        self.num_caller_limbs = len(limbs)
        self.active = np.flatnonzero(observed.any(0))  # (Ja,) joints that are variables
        position = np.full(J, -1)
        position[self.active] = np.arange(self.active.size)
        self.limb_ids = np.flatnonzero((position[limbs] >= 0).all(1))  # (La,) caller limb rows
        self.limbs = position[limbs[self.limb_ids]].reshape(-1, 2)  # in active-joint indices
        limb_row = np.full(len(limbs), -1)
        limb_row[self.limb_ids] = np.arange(self.limb_ids.size)
        pairs = pairs[np.isin(pairs, self.limb_ids).all(1)]
        self.pairs = limb_row[pairs].reshape(-1, 2)  # (S, 2) into the La lengths
        Ja, La, S = self.active.size, self.limb_ids.size, len(self.pairs)

        seen = observed[:, self.active]
        self.obs_index = np.flatnonzero(seen.reshape(-1))  # (M,) flat t * Ja + j
        self.obs_value = poses[:, self.active].reshape(-1, 3)[self.obs_index]
        M = self.obs_index.size
        self.obs_scale = np.sqrt(weights.regularisation / M) * confidence[:, self.active].reshape(-1)[self.obs_index]
        self.limb_scale = np.sqrt(weights.limb / max(T * La, 1))
        self.symmetry_scale = np.sqrt(weights.symmetry / max(S, 1))
        self.order = int(temporal_order)
        # D^k X / dt^k = fps^k D^k X, in time units of the reference interval: (fps dt_ref)^k D^k X.
        rate = (float(fps) * TEMPORAL_REFERENCE_INTERVAL_S) ** self.order
        self.temporal_scale = rate * np.sqrt(weights.temporal / max((T - self.order) * Ja * 3, 1))
        self.robust_c2 = np.maximum(np.repeat(self.obs_scale, 3) * robust_scale, 1e-150) ** 2
        self.num_joint_vars = T * Ja * 3
        self.bandwidth = 3 * Ja * self.order  # normal matrix couples frames t .. t + order

        # Start: gaps interpolated, then a 5-frame running median, which removes isolated
        # outliers so that the first steps are not spent undoing them.
        start = median_filter(_interpolate_gaps(poses[:, self.active], seen), size=(5, 1, 1), mode="nearest")
        lengths = np.linalg.norm(poses[:, limbs[self.limb_ids, 0]] - poses[:, limbs[self.limb_ids, 1]], axis=2)
        filled = np.linalg.norm(start[:, self.limbs[:, 0]] - start[:, self.limbs[:, 1]], axis=2)
        median = np.array([np.median(c[np.isfinite(c)]) if np.isfinite(c).any() else np.median(f)
                           for c, f in zip(lengths.T, filled.T)])
        self.x0 = np.concatenate([start.reshape(-1), median.reshape(-1)])
        self._build_jacobian_pattern()

    # ------------------------------------------------------------------ residuals
    def _split(self, x):
        return x[: self.num_joint_vars].reshape(self.shape[0], -1, 3), x[self.num_joint_vars :]

    def unpack(self, x):
        X, lengths = self._split(x)
        poses = np.full((*self.shape, 3), np.nan)
        poses[:, self.active] = X
        out_lengths = np.full(self.num_caller_limbs, np.nan)
        out_lengths[self.limb_ids] = lengths
        return poses, out_lengths

    def _blocks(self, x):
        X, lengths = self._split(x)
        T = X.shape[0]
        data = self.obs_scale[:, None] * (X.reshape(-1, 3)[self.obs_index] - self.obs_value)
        diff = X[:, self.limbs[:, 0]] - X[:, self.limbs[:, 1]]  # (T, La, 3)
        norm = np.linalg.norm(diff, axis=2)
        limb = self.limb_scale * (norm - lengths)
        symmetry = self.symmetry_scale * (lengths[self.pairs[:, 0]] - lengths[self.pairs[:, 1]])
        temporal = self.temporal_scale * (np.diff(X, n=self.order, axis=0) if T > self.order else X[:0])
        return (data.reshape(-1), limb.reshape(-1), symmetry, temporal.reshape(-1)), (diff, norm)

    def residuals(self, x):
        return np.concatenate(self._blocks(x)[0])

    def _rho(self, data):
        """Soft-L1 of the data residuals, scale ``obs_scale * robust_scale``: ~r^2 below it,
        ~2 c |r| above."""
        return 2.0 * self.robust_c2 * (np.sqrt(1.0 + data**2 / self.robust_c2) - 1.0)

    def cost(self, x) -> float:
        (data, limb, symmetry, temporal), _ = self._blocks(x)
        return float(self._rho(data).sum() + (limb**2).sum() + (symmetry**2).sum() + (temporal**2).sum())

    def terms(self, x) -> dict:
        (data, limb, symmetry, temporal), _ = self._blocks(x)
        return {
            "regularisation": float(self._rho(data).sum()), "limb": float((limb**2).sum()),
            "symmetry": float((symmetry**2).sum()), "temporal": float((temporal**2).sum()),
        }

    def irls_weights(self, r):
        """(m,) IRLS weights rho'(r^2): 1 / sqrt(1 + r^2 / c^2) on the data rows, 1 elsewhere."""
        w = np.ones(r.size)
        m = self.robust_c2.size
        w[:m] = 1.0 / np.sqrt(1.0 + r[:m] ** 2 / self.robust_c2)
        return w

    # ------------------------------------------------------------------ Jacobian
    def _build_jacobian_pattern(self):
        """Fixed CSR pattern of the Jacobian; ``jacobian`` only rewrites the limb entries."""
        T, Ja, La, S = self.shape[0], self.active.size, self.limbs.shape[0], len(self.pairs)
        M = self.obs_index.size
        nx = self.num_joint_vars
        rows, cols, vals = [], [], []

        def add(r, c, v):
            rows.append(np.asarray(r).reshape(-1))
            cols.append(np.asarray(c).reshape(-1))
            vals.append(np.broadcast_to(v, np.asarray(r).reshape(-1).shape).astype(float))

        # data rows: d/dX = obs_scale * I
        add(np.arange(3 * M), 3 * self.obs_index[:, None] + np.arange(3), np.repeat(self.obs_scale, 3))
        # limb rows (t, l): +u on X[t, a], -u on X[t, b], -1 on l (values refilled per call)
        limb_row = 3 * M + np.arange(T * La).reshape(T, La)
        t = np.arange(T)[:, None]
        col_a = 3 * (t * Ja + self.limbs[:, 0])[..., None] + np.arange(3)  # (T, La, 3)
        col_b = 3 * (t * Ja + self.limbs[:, 1])[..., None] + np.arange(3)
        first_limb_entry = sum(r.size for r in rows)
        add(np.repeat(limb_row[..., None], 3, axis=2), col_a, 0.0)
        add(np.repeat(limb_row[..., None], 3, axis=2), col_b, 0.0)
        add(limb_row, nx + np.broadcast_to(np.arange(La), (T, La)), -self.limb_scale)
        num_limb_entries = sum(r.size for r in rows) - first_limb_entry
        # symmetry rows: +s on l_left, -s on l_right
        sym_row = 3 * M + T * La + np.arange(S)
        add(sym_row, nx + self.pairs[:, 0], self.symmetry_scale)
        add(sym_row, nx + self.pairs[:, 1], -self.symmetry_scale)
        # temporal rows: finite differences of order 1 (X[t+1] - X[t]) or 2 (X[t+2] - 2 X[t+1] + X[t])
        num_temp = max(T - self.order, 0) * Ja * 3
        temp_row = 3 * M + T * La + S + np.arange(num_temp)
        stencil = (-1.0, 1.0) if self.order == 1 else (1.0, -2.0, 1.0)
        for shift, coefficient in enumerate(stencil):
            add(temp_row, shift * 3 * Ja + np.arange(num_temp), coefficient * self.temporal_scale)

        rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        shape = (3 * M + T * La + S + num_temp, nx + La)
        # Order of the COO entries inside the CSR arrays, so values can be written in place.
        order = sp.csr_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
        self._position = np.empty(rows.size, dtype=np.int64)
        self._position[order.data.astype(np.int64) - 1] = np.arange(rows.size)
        self._jac = order
        self._jac.data = vals[order.data.astype(np.int64) - 1]
        self._limb_entries = slice(first_limb_entry, first_limb_entry + num_limb_entries)
        self._limb_sizes = (T * La * 3, T * La * 3, T * La)

    def jacobian(self, x):
        _, (diff, norm) = self._blocks(x)
        unit = (diff / np.maximum(norm, 1e-12)[..., None]).reshape(-1) * self.limb_scale
        na, nb, nl = self._limb_sizes
        values = np.concatenate([unit, -unit, np.full(nl, -self.limb_scale)])
        self._jac.data[self._position[self._limb_entries]] = values
        return self._jac.copy()


def _check_inputs(poses, confidence, limbs, pairs, robust_scale):
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 3 or poses.shape[2] != 3 or poses.shape[0] < 1:
        raise ValueError(f"refine_track: poses must be (T, J, 3), got shape {poses.shape}")
    T, J = poses.shape[:2]
    confidence = np.ones((T, J)) if confidence is None else np.asarray(confidence, dtype=float)
    if confidence.shape != (T, J):
        raise ValueError(f"refine_track: confidence must be (T, J) = {(T, J)}, got {confidence.shape}")
    confidence = np.where(np.isfinite(confidence), confidence, 0.0)
    if np.any(confidence < 0):
        raise ValueError("refine_track: confidence must be >= 0")
    if not (np.isfinite(robust_scale) and robust_scale > 0):
        raise ValueError(f"refine_track: robust_scale_m must be > 0, got {robust_scale}")
    limbs = np.asarray(limbs, dtype=int).reshape(-1, 2)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if limbs.size and (limbs.min() < 0 or limbs.max() >= J):
        raise ValueError(f"refine_track: limbs index joints outside 0..{J - 1}")
    if pairs.size and (pairs.min() < 0 or pairs.max() >= len(limbs)):
        raise ValueError(f"refine_track: symmetric_pairs index limbs outside 0..{len(limbs) - 1}")
    return poses, confidence, limbs, pairs


def _check_settings(caller: str, temporal_order: int, fps: float) -> None:
    if temporal_order not in (1, 2):
        raise ValueError(f"{caller}: temporal_order must be 1 or 2, got {temporal_order}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{caller}: fps must be a positive frame rate, got {fps}")


def _interpolate_gaps(poses: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(T, J, 3) with each joint's missing frames linearly interpolated over time (held constant
    before the first and after the last observation). Every joint must be observed once."""
    T, J = observed.shape
    out = np.array(poses, dtype=float)
    frames = np.arange(T)
    for j in range(J):  # a loop over joints (17), each interpolation vectorised over time
        seen = np.flatnonzero(observed[:, j])
        if seen.size == T:
            continue
        for k in range(3):
            out[:, j, k] = np.interp(frames, seen, poses[seen, j, k])
    return out
