"""Numerical helpers of the camera models: Horner, fold detection, Newton inverses.

Written by hand rather than with scipy.optimize: the inverses run on millions of points at a
time, each with its own tiny (1D or 2x2) problem, so they are vectorized Newton iterations
with a per-point convergence test (as projectaria_tools' ``CameraNewtonsMethod`` does per point).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

# Newton: at most this many iterations; a point is done once its step is below the tolerance
# (normalized image units or radians: < 1e-8 px for any focal length below 1e4 px).
MAX_NEWTON_ITERATIONS = 20
NEWTON_TOLERANCE = 1e-12
# Iterate on whole blocks (no gather/scatter) while more than this share of points is active.
_DENSE_SHARE = 0.25


def first_crossing(h: Callable[[np.ndarray], np.ndarray], upper: float, samples: int = 4001) -> float:
    """Smallest ``s`` in ``(0, upper]`` where ``h(s) <= 0``, or ``inf`` when ``h > 0`` throughout.

    ``h`` is evaluated on a dense grid (geometric when ``upper`` is large) and the first sign
    change is refined by 60 bisection steps (to float64 resolution). Used to find where a radial
    distortion stops being one-to-one.
    """
    if upper > 10.0:
        grid = np.concatenate([[0.0], np.geomspace(1e-6, upper, samples)])
    else:
        grid = np.linspace(0.0, upper, samples)
    values = h(grid[1:])
    bad = np.flatnonzero(~(values > 0))
    if bad.size == 0:
        return float("inf")
    i = bad[0] + 1  # grid index of the first sample with h <= 0; grid[i - 1] has h > 0 (or is 0)
    lo, hi = grid[i - 1], grid[i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if h(np.array([mid]))[0] > 0:
            lo = mid
        else:
            hi = mid
    return float(lo)


def tangential_lipschitz(p: tuple[float, float], rho: np.ndarray) -> np.ndarray:
    """Upper bound of the spectral norm of the Jacobian of the tangential term
    ``[p0 (2x^2 + r^2) + 2 p1 x y, p1 (2y^2 + r^2) + 2 p0 x y]`` on the disk ``|(x, y)| <= rho``.

    The Jacobian is ``[[6p0x+2p1y, 2p1x+2p0y], [2p1x+2p0y, 2p0x+6p1y]]``; each entry is bounded
    by ``6|p| rho`` or ``2|p| rho``, so its Frobenius norm is at most ``sqrt(80) |p| rho``.
    """
    return np.sqrt(80.0) * np.hypot(p[0], p[1]) * rho


def horner(u: np.ndarray, coeffs: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = coeffs[0] + coeffs[1] u + ... + coeffs[-1] u^(K-1)``, in place (no temporaries)."""
    if len(coeffs) == 1:
        out.fill(coeffs[0])
        return out
    np.multiply(u, coeffs[-1], out=out)
    for c in coeffs[-2:0:-1]:
        out += c
        out *= u
    out += coeffs[0]
    return out


def solve_2d(distort, target_u: np.ndarray, target_v: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Newton on ``distort(x, y) = (target_u, target_v)`` for each point; ``x``, ``y`` (n,) hold the
    initial guess and are updated in place. Returns (n,) bool: converged (step < tolerance).

    ``distort(x, y) -> (u, v, du/dx, du/dy, dv/dx, dv/dy)``. Points whose guess is NaN are skipped.
    The first iterations run on whole arrays (cheaper than gathering while most points are still
    moving); the stragglers are then iterated alone.
    """
    n = len(x)
    converged = np.zeros(n, dtype=bool)
    alive = np.isfinite(x) & np.isfinite(y)
    index = None  # None: dense mode over all points
    for _ in range(MAX_NEWTON_ITERATIONS):
        if index is None:
            xs, ys, tu, tv = x, y, target_u, target_v
        else:
            xs, ys, tu, tv = x[index], y[index], target_u[index], target_v[index]
        fu, fv, j00, j01, j10, j11 = distort(xs, ys)
        eu, ev = tu - fu, tv - fv
        det = j00 * j11 - j01 * j10
        sx = (j11 * eu - j01 * ev) / det
        sy = (j00 * ev - j10 * eu) / det
        small = sx * sx + sy * sy < NEWTON_TOLERANCE**2
        if index is None:
            x += sx
            y += sy
            converged |= small
            alive &= np.isfinite(x) & np.isfinite(y)
            pending = alive & ~converged
            remaining = np.count_nonzero(pending)
            if remaining == 0:
                break
            if remaining < _DENSE_SHARE * n:
                index = np.flatnonzero(pending)
        else:
            x[index] = xs + sx
            y[index] = ys + sy
            converged[index[small]] = True
            index = index[~small & np.isfinite(sx) & np.isfinite(sy)]
            if index.size == 0:
                break
    return converged


class OddPolynomial:
    """``g(s) = s (c0 + c1 s^2 + c2 s^4 + ...)`` (Kannala-Brandt / Aria radial model) on ``[0, s_max)``.

    ``s_max`` is where ``g`` stops being increasing (or ``upper``), optionally cut further by
    ``extra_limit`` (a function of ``(s, g(s))`` that must stay positive). The inverse starts
    from a table of ``s`` at 4096 evenly spaced values of ``g`` (an O(1) lookup, good to ~1e-7)
    and is polished by Newton.
    """

    TABLE_SIZE = 4096

    def __init__(self, coeffs, upper: float, extra_limit=None) -> None:
        self.coeffs = np.asarray(coeffs, dtype=np.float64)
        self.dcoeffs = self.coeffs * (2 * np.arange(len(self.coeffs)) + 1)  # g'(s) = sum (2i+1) c_i s^2i

        def h(s: np.ndarray) -> np.ndarray:
            slope = self.derivative(s)
            if extra_limit is not None:
                slope = np.minimum(slope, extra_limit(s, self(s)))
            return slope

        self.s_max = min(first_crossing(h, upper), upper)
        self.g_max = float(self(np.array([self.s_max]))[0])
        # s at evenly spaced g: invert a fine s -> g table, then polish those 4096 values.
        fine_s = np.linspace(0.0, self.s_max, 16 * self.TABLE_SIZE)
        self._g_step = self.g_max / (self.TABLE_SIZE - 1)
        g_grid = np.arange(self.TABLE_SIZE) * self._g_step
        s_grid = np.interp(g_grid, self(fine_s), fine_s)
        for _ in range(3):
            step = (g_grid - self(s_grid)) / np.maximum(self.derivative(s_grid), 1e-6)
            s_grid = np.clip(s_grid + step, 0, self.s_max)
        self._table = np.append(s_grid, s_grid[-1])  # one spare entry for the lookup at g_max

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return s * np.polynomial.polynomial.polyval(s * s, self.coeffs)

    def derivative(self, s: np.ndarray) -> np.ndarray:
        return np.polynomial.polynomial.polyval(s * s, self.dcoeffs)

    def inverse(self, g: np.ndarray) -> np.ndarray:
        """``(n,)`` values in ``[0, g_max)`` -> ``s`` with ``g(s) = value``; NaN outside or unconverged."""
        inside = (g >= 0) & (g < self.g_max)  # False for NaN
        position = np.where(inside, g, 0.0) / self._g_step
        cell = position.astype(np.intp)
        position -= cell
        s = self._table[cell]
        s += position * (self._table[cell + 1] - s)
        converged = np.zeros(len(g), dtype=bool)
        u, value, slope = np.empty_like(s), np.empty_like(s), np.empty_like(s)
        for _ in range(MAX_NEWTON_ITERATIONS):
            np.multiply(s, s, out=u)
            horner(u, self.coeffs, value)
            value *= s
            horner(u, self.dcoeffs, slope)
            np.subtract(g, value, out=value)
            value /= slope  # the Newton step
            s += value
            np.clip(s, 0.0, self.s_max, out=s)
            converged |= np.abs(value) < NEWTON_TOLERANCE
            if converged[inside].all():
                break
        s[~(inside & converged)] = np.nan
        return s
