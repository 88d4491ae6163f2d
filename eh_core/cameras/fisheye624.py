"""Project Aria ``FisheyeRadTanThinPrism`` (Fisheye624), as projectaria_tools defines it.

``params = [f, cu, cv, k0..k5, p0, p1, s0..s3]`` (15 values, one focal length). For a point
``(x, y, z)`` in the camera frame (projectaria_tools ``FisheyeRadTanThinPrism.h`` and the
"Camera Intrinsic Models" page of its docs)::

    theta = atan(|(x, y)| / z),  phi = atan2(y, x)
    r(theta) = theta + k0 theta^3 + k1 theta^5 + k2 theta^7 + k3 theta^9 + k4 theta^11 + k5 theta^13
    (xr, yr) = r(theta) (cos phi, sin phi)                 # radially distorted point
    rd^2 = xr^2 + yr^2
    ud = xr + p0 (2 xr^2 + rd^2) + 2 p1 xr yr + s0 rd^2 + s1 rd^4
    vd = yr + p1 (2 yr^2 + rd^2) + 2 p0 xr yr + s2 rd^2 + s3 rd^4
    (u, v) = f (ud, vd) + (cu, cv)

The tangential and thin-prism terms act on the radially distorted point ``(xr, yr)``, not on
``(x/z, y/z)``; Aria's ``p0`` goes with ``x`` (OpenCV's ``p1`` goes with ``y``). The last radial
power is theta^13 (six coefficients on theta^3..theta^13).

Valid field of view: ``theta < theta_max``, the first angle where either ``r(theta)`` stops
increasing, or the tangential + thin-prism Jacobian bound reaches 1/2 at radius ``r(theta)``
(there the 2D map ``(xr, yr) -> (ud, vd)`` is a contraction away from identity, so it is one-to-
one and Newton converges), or pi/2. Beyond it ``project`` gives NaN and ``unproject`` gives NaN.
projectaria_tools itself projects ``(x, y, z)`` and ``-(x, y, z)`` to the same pixel; here points
with ``z <= 0`` are NaN.
"""

from __future__ import annotations

import numpy as np

from eh_core.cameras.base import CameraModel, image_size, scaled_principal_point, scaled_size
from eh_core.cameras.numerics import OddPolynomial, horner, solve_2d, tangential_lipschitz

_TINY = 1e-300  # guards 0/0 on the optical axis: there the numerator is exactly 0 as well
NUM_PARAMS = 15


class AriaFisheye624Camera(CameraModel):
    """Aria FisheyeRadTanThinPrism camera. ``params`` (15,), image ``width x height`` pixels."""

    def __init__(self, params, width: int, height: int) -> None:
        p = np.array(params, dtype=np.float64).reshape(-1)
        if p.size != NUM_PARAMS or not np.all(np.isfinite(p)):
            raise ValueError(
                "AriaFisheye624Camera: params must be 15 finite values [f, cu, cv, k0..k5, p0, p1, s0..s3], "
                f"got {p.size}: {p.tolist()}"
            )
        if p[0] <= 0:
            raise ValueError(f"AriaFisheye624Camera: focal length must be positive, got {p[0]}")
        p.flags.writeable = False
        self.params = p
        self.width, self.height = image_size(width, height, "AriaFisheye624Camera")
        self._f, self._cu, self._cv = p[0], p[1], p[2]
        self._k = p[3:9]
        self._p0, self._p1 = p[9], p[10]
        self._s = p[11:15]
        self._radial = OddPolynomial(np.concatenate([[1.0], self._k]), upper=np.pi / 2, extra_limit=self._margin)
        self.theta_max = self._radial.s_max
        self.rho_max = self._radial.g_max  # largest valid |(xr, yr)|

    def __repr__(self) -> str:
        return f"AriaFisheye624Camera(params={self.params.tolist()}, width={self.width}, height={self.height})"

    def _margin(self, theta: np.ndarray, rho: np.ndarray) -> np.ndarray:
        """1/2 minus a bound of the tangential + thin-prism Jacobian norm on the disk of radius rho."""
        s0, s1, s2, s3 = np.abs(self._s)
        prism = 2 * rho * np.hypot(s0 + 2 * s1 * rho**2, s2 + 2 * s3 * rho**2)  # rank one: exact norm bound
        return 0.5 - tangential_lipschitz((self._p0, self._p1), rho) - prism

    @property
    def max_angle(self) -> float:
        return float(self.theta_max)

    def scaled(self, factor: float) -> AriaFisheye624Camera:
        w, h = scaled_size(self.width, self.height, factor, "AriaFisheye624Camera.scaled")
        p = self.params.copy()
        p[0] *= factor
        p[1] = scaled_principal_point(p[1], factor)
        p[2] = scaled_principal_point(p[2], factor)
        return AriaFisheye624Camera(p, w, h)

    # ------------------------------------------------------------------ blocks
    def _project_block(self, points: np.ndarray, out: np.ndarray) -> None:
        # Hot path (benchmarks/cameras.py): in-place ufuncs on cache-sized blocks, no temporaries.
        n = len(points)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        rr, theta, u2, rho = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        np.multiply(x, x, out=rr)
        np.multiply(y, y, out=u2)
        rr += u2
        np.sqrt(rr, out=rr)  # |(x, y)|
        np.arctan2(rr, z, out=theta)  # = atan(|(x, y)| / z) for z > 0
        invalid = theta >= self.theta_max
        invalid |= z <= 0
        np.multiply(theta, theta, out=u2)
        horner(u2, self._radial.coeffs, rho)
        rho *= theta  # r(theta)
        np.maximum(rr, _TINY, out=rr)
        np.divide(rho, rr, out=rr)  # r(theta) / |(x, y)|: (xr, yr) = (x, y) * this
        np.multiply(rho, rho, out=rho)  # rd^2
        xr, yr = np.multiply(x, rr, out=theta), np.multiply(y, rr, out=u2)
        # ud = xr (1 + 2 p0 xr + 2 p1 yr) + rd^2 (p0 + s0 + s1 rd^2); vd likewise with p1, s2, s3.
        common = np.multiply(xr, 2 * self._p0, out=np.empty(n))
        common += 1.0
        extra = np.multiply(yr, 2 * self._p1, out=rr)
        common += extra
        s0, s1, s2, s3 = self._s
        u, v = out[:, 0], out[:, 1]
        rows = ((u, xr, self._p0, s0, s1, self._cu), (v, yr, self._p1, s2, s3, self._cv))
        for res, r_lin, p_lin, s_sq, s_quad, c in rows:
            np.multiply(rho, s_quad, out=extra)
            extra += p_lin + s_sq
            extra *= rho
            np.multiply(r_lin, common, out=res)
            res += extra
            res *= self._f
            res += c
        np.copyto(u, np.nan, where=invalid)
        np.copyto(v, np.nan, where=invalid)

    def _distort_tangential(self, xr: np.ndarray, yr: np.ndarray):
        """``(xr, yr) -> (ud, vd)`` and its 2x2 Jacobian (rows d ud, d vd)."""
        p0, p1 = self._p0, self._p1
        s0, s1, s2, s3 = self._s
        r2 = xr * xr + yr * yr
        common = 1 + 2 * p0 * xr + 2 * p1 * yr
        ud = xr * common + r2 * (p0 + s0 + s1 * r2)
        vd = yr * common + r2 * (p1 + s2 + s3 * r2)
        prism_u = 2 * (s0 + 2 * s1 * r2)
        prism_v = 2 * (s2 + 2 * s3 * r2)
        cross = 2 * (p1 * xr + p0 * yr)
        j00 = 1 + 6 * p0 * xr + 2 * p1 * yr + xr * prism_u
        j01 = cross + yr * prism_u
        j10 = cross + xr * prism_v
        j11 = 1 + 6 * p1 * yr + 2 * p0 * xr + yr * prism_v
        return ud, vd, j00, j01, j10, j11

    def _unproject_block(self, pixels: np.ndarray, out: np.ndarray) -> None:
        ud = (pixels[:, 0] - self._cu) / self._f
        vd = (pixels[:, 1] - self._cv) / self._f
        # 1) Newton on the 2D tangential + thin-prism map, starting at (ud, vd). A pixel farther
        #    than 1.5 rho_max cannot be the image of the valid disk (|T| <= rho / 2 there): skip it.
        far = np.hypot(ud, vd) >= 1.5 * self.rho_max
        xr, yr = ud.copy(), vd.copy()
        xr[far] = np.nan
        converged = solve_2d(self._distort_tangential, ud, vd, xr, yr)
        rho = np.hypot(xr, yr)
        rho[~converged] = np.nan
        # 2) theta from r(theta) = rho (NaN for rho >= rho_max or no convergence).
        theta = self._radial.inverse(rho)
        s = np.sin(theta) / np.maximum(rho, _TINY)
        np.multiply(xr, s, out=out[:, 0])
        np.multiply(yr, s, out=out[:, 1])
        np.cos(theta, out=out[:, 2])
