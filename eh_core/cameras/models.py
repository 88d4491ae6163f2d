"""Pinhole, OpenCV radial-tangential and OpenCV fisheye (Kannala-Brandt) camera models.

Formulas (``a = x/z``, ``b = y/z``, ``r^2 = a^2 + b^2``; see ``docs/cameras.md``):

* ``PinholeCamera``: ``u = fx a + cx``, ``v = fy b + cy``.
* ``OpenCVCamera`` (``cv2.projectPoints``): ``R = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 +
  k5 r^4 + k6 r^6)``, ``a' = a R + 2 p1 a b + p2 (r^2 + 2a^2)``, ``b' = b R + p1 (r^2 + 2b^2) +
  2 p2 a b``, ``u = fx a' + cx``, ``v = fy b' + cy``.
* ``OpenCVFisheyeCamera`` (``cv2.fisheye.projectPoints``, COLMAP ``OPENCV_FISHEYE``):
  ``theta = atan(r)``, ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``,
  ``u = fx theta_d a / r + cx``, ``v = fy theta_d b / r + cy``.

Valid field of view (where ``project`` is finite): in front of the camera and inside the region
where the distortion is provably one-to-one (``max_angle``): the radial map must still be
increasing, and for OpenCV the tangential term must stay small against it. A wrong-but-plausible
pixel from a folded-over polynomial is never returned.
"""

from __future__ import annotations

import numpy as np

from eh_core.cameras.base import (
    CameraModel,
    image_size,
    intrinsic_matrix,
    normalize_rays,
    scaled_principal_point,
    scaled_size,
)
from eh_core.cameras.numerics import OddPolynomial, first_crossing, horner, solve_2d, tangential_lipschitz

_TINY = 1e-300  # guards 0/0 on the optical axis: there the numerator is exactly 0 as well


def _scaled_K(K: np.ndarray, factor: float) -> np.ndarray:
    out = K.copy()
    out[0, 0] *= factor
    out[1, 1] *= factor
    out[0, 2] = scaled_principal_point(K[0, 2], factor)
    out[1, 2] = scaled_principal_point(K[1, 2], factor)
    return out


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


class PinholeCamera(CameraModel):
    """Undistorted pinhole camera. ``K`` 3x3 (no skew), image ``width x height`` pixels."""

    def __init__(self, K: np.ndarray, width: int, height: int) -> None:
        self.K = _readonly(intrinsic_matrix(K, "PinholeCamera"))
        self.width, self.height = image_size(width, height, "PinholeCamera")
        self._fx, self._fy, self._cx, self._cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]

    def __repr__(self) -> str:
        return f"PinholeCamera(K={self.K.tolist()}, width={self.width}, height={self.height})"

    @property
    def max_angle(self) -> float:
        return float(np.pi / 2)

    def scaled(self, factor: float) -> PinholeCamera:
        w, h = scaled_size(self.width, self.height, factor, "PinholeCamera.scaled")
        return PinholeCamera(_scaled_K(self.K, factor), w, h)

    def _project_block(self, points: np.ndarray, out: np.ndarray) -> None:
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        inv_z = 1.0 / z
        u, v = out[:, 0], out[:, 1]
        np.multiply(x, inv_z, out=u)
        u *= self._fx
        u += self._cx
        np.multiply(y, inv_z, out=v)
        v *= self._fy
        v += self._cy
        behind = ~(z > 0)
        behind |= np.isnan(x)  # a NaN x or y must blank both coordinates
        behind |= np.isnan(y)
        np.copyto(u, np.nan, where=behind)
        np.copyto(v, np.nan, where=behind)

    def _unproject_block(self, pixels: np.ndarray, out: np.ndarray) -> None:
        a = (pixels[:, 0] - self._cx) / self._fx
        b = (pixels[:, 1] - self._cy) / self._fy
        normalize_rays(a, b, np.ones_like(a), out)


class OpenCVCamera(CameraModel):
    """OpenCV radial-tangential model, exactly ``cv2.projectPoints``.

    ``dist = (k1, k2, p1, p2[, k3[, k4, k5, k6]])`` (4, 5 or 8 values; the rational model when
    k4..k6 are given). Valid where the undistorted radius ``r = |(x/z, y/z)|`` is below
    ``r_max``: the first radius where ``min(dR/dr, R) <= 2 L`` (``L`` bounds the tangential
    Jacobian), so the distortion map is one-to-one inside (``inf`` when it never folds).
    """

    def __init__(self, K: np.ndarray, dist, width: int, height: int) -> None:
        self.K = _readonly(intrinsic_matrix(K, "OpenCVCamera"))
        self.width, self.height = image_size(width, height, "OpenCVCamera")
        d = np.asarray(dist, dtype=np.float64).reshape(-1)
        if d.size not in (4, 5, 8) or not np.all(np.isfinite(d)):
            raise ValueError(
                f"OpenCVCamera: dist must be 4, 5 or 8 finite values (k1,k2,p1,p2[,k3[,k4,k5,k6]]), got {d.tolist()}"
            )
        self.dist = _readonly(d)
        full = np.zeros(8)
        full[: d.size] = d
        k1, k2, p1, p2, k3, k4, k5, k6 = full
        self._fx, self._fy, self._cx, self._cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        self._p1, self._p2 = p1, p2
        self._num = np.array([1.0, k1, k2, k3])
        self._den = np.array([1.0, k4, k5, k6])
        self._rational = bool(k4 or k5 or k6)
        self.r_max = first_crossing(self._fold_margin, upper=1e4)
        self._r2_max = self.r_max**2
        self._build_table()

    def __repr__(self) -> str:
        return (
            f"OpenCVCamera(K={self.K.tolist()}, dist={self.dist.tolist()}, "
            f"width={self.width}, height={self.height})"
        )

    # ------------------------------------------------------------------ radial helpers
    def _radial(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R(u) and dR/du at ``u = r^2``."""
        n = np.polynomial.polynomial.polyval(u, self._num)
        d = np.polynomial.polynomial.polyval(u, self._den)
        dn = np.polynomial.polynomial.polyval(u, self._num[1:] * (1, 2, 3))
        dd = np.polynomial.polynomial.polyval(u, self._den[1:] * (1, 2, 3))
        return n / d, (dn * d - n * dd) / (d * d)

    def _fold_margin(self, r: np.ndarray) -> np.ndarray:
        """Positive while the distortion is one-to-one out to radius ``r``."""
        u = r * r
        radial, dradial = self._radial(u)
        slope = radial + 2 * u * dradial  # d(r R)/dr
        denominator_ok = np.polynomial.polynomial.polyval(u, self._den) > 0
        margin = np.minimum(slope, radial) - 2 * tangential_lipschitz((self._p1, self._p2), r)
        return np.where(denominator_ok, margin, -1.0)

    def _build_table(self) -> None:
        """Radial-only inverse table (initial guesses for unproject), out to where the image needs."""
        corner_u = np.array([-0.5, self.width - 0.5]) - self._cx
        corner_v = np.array([-0.5, self.height - 0.5]) - self._cy
        rho_needed = 2.0 * np.hypot(np.abs(corner_u).max() / self._fx, np.abs(corner_v).max() / self._fy)
        r_end = min(self.r_max, 1e4)
        r = np.linspace(0.0, r_end, 4096)
        g = r * self._radial(r * r)[0]
        if g[-1] > rho_needed:  # don't waste the table's resolution far outside the image
            r_end = float(np.interp(rho_needed, g, r))
            r = np.linspace(0.0, r_end, 4096)
            g = r * self._radial(r * r)[0]
        self._table_r, self._table_g = r, g

    @property
    def max_angle(self) -> float:
        return float(np.arctan(self.r_max))

    def scaled(self, factor: float) -> OpenCVCamera:
        w, h = scaled_size(self.width, self.height, factor, "OpenCVCamera.scaled")
        return OpenCVCamera(_scaled_K(self.K, factor), self.dist, w, h)

    # ------------------------------------------------------------------ blocks
    def _project_block(self, points: np.ndarray, out: np.ndarray) -> None:
        n = len(points)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        a, b, r2, radial, t = (np.empty(n) for _ in range(5))
        np.divide(x, z, out=a)
        np.divide(y, z, out=b)
        np.multiply(a, a, out=r2)
        np.multiply(b, b, out=t)
        r2 += t
        horner(r2, self._num, radial)
        if self._rational:
            radial /= horner(r2, self._den, t)
        p1, p2 = self._p1, self._p2
        u, v = out[:, 0], out[:, 1]
        # u = fx (a R + 2 p1 a b + p2 (r^2 + 2 a^2)) + cx
        np.multiply(a, radial, out=u)
        np.multiply(a, b, out=t)  # t = a b
        u += (2 * p1) * t
        v[:] = r2
        v += (2 * a) * a
        u += p2 * v
        u *= self._fx
        u += self._cx
        # v = fy (b R + p1 (r^2 + 2 b^2) + 2 p2 a b) + cy
        t *= 2 * p2
        np.multiply(b, b, out=a)
        a *= 2
        a += r2
        a *= p1
        t += a
        np.multiply(b, radial, out=v)
        v += t
        v *= self._fy
        v += self._cy
        invalid = ~((z > 0) & (r2 < self._r2_max))
        np.copyto(u, np.nan, where=invalid)
        np.copyto(v, np.nan, where=invalid)

    def _distort(self, a: np.ndarray, b: np.ndarray):
        """Distorted normalized point and its 2x2 Jacobian, for Newton in ``_unproject_block``."""
        p1, p2 = self._p1, self._p2
        _, k1, k2, k3 = self._num
        u = a * a + b * b
        radial = 1 + u * (k1 + u * (k2 + u * k3))
        dradial = k1 + u * (2 * k2 + 3 * k3 * u)  # dR/du
        if self._rational:
            _, k4, k5, k6 = self._den
            den = 1 + u * (k4 + u * (k5 + u * k6))
            dden = k4 + u * (2 * k5 + 3 * k6 * u)
            radial /= den
            dradial = (dradial - radial * dden) / den
        ab = a * b
        da = a * radial + 2 * p1 * ab + p2 * (u + 2 * a * a)
        db = b * radial + p1 * (u + 2 * b * b) + 2 * p2 * ab
        cross = 2 * ab * dradial + 2 * p1 * a + 2 * p2 * b
        j00 = radial + 2 * a * a * dradial + 2 * p1 * b + 6 * p2 * a
        j11 = radial + 2 * b * b * dradial + 6 * p1 * b + 2 * p2 * a
        return da, db, j00, cross, cross, j11  # the Jacobian is symmetric

    def _unproject_block(self, pixels: np.ndarray, out: np.ndarray) -> None:
        # Written by hand, not cv2.undistortPoints: OpenCV runs a fixed number of fixed-point
        # iterations with no convergence test, which misses 1e-4 px with strong distortion and
        # cannot report the pixels it failed on.
        da = (pixels[:, 0] - self._cx) / self._fx
        db = (pixels[:, 1] - self._cy) / self._fy
        rho = np.hypot(da, db)
        # initial guess: invert the radial part alone from a table
        scale = np.interp(rho, self._table_g, self._table_r) / np.maximum(rho, _TINY)
        scale[rho == 0] = 1.0
        a, b = da * scale, db * scale
        converged = solve_2d(self._distort, da, db, a, b)
        ok = converged & (a * a + b * b < self._r2_max)
        a[~ok] = np.nan
        normalize_rays(a, b, np.ones_like(a), out)


class OpenCVFisheyeCamera(CameraModel):
    """Kannala-Brandt fisheye, exactly ``cv2.fisheye.projectPoints`` / COLMAP ``OPENCV_FISHEYE``.

    ``dist = (k1, k2, k3, k4)``. Valid for ``theta < theta_max``: the first angle where
    ``theta_d(theta)`` stops increasing, at most pi/2.
    """

    def __init__(self, K: np.ndarray, dist, width: int, height: int) -> None:
        self.K = _readonly(intrinsic_matrix(K, "OpenCVFisheyeCamera"))
        self.width, self.height = image_size(width, height, "OpenCVFisheyeCamera")
        d = np.asarray(dist, dtype=np.float64).reshape(-1)
        if d.size != 4 or not np.all(np.isfinite(d)):
            raise ValueError(f"OpenCVFisheyeCamera: dist must be 4 finite values (k1..k4), got {d.tolist()}")
        self.dist = _readonly(d)
        self._fx, self._fy, self._cx, self._cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        self._radial = OddPolynomial(np.concatenate([[1.0], d]), upper=np.pi / 2)
        self.theta_max = self._radial.s_max

    def __repr__(self) -> str:
        return (
            f"OpenCVFisheyeCamera(K={self.K.tolist()}, dist={self.dist.tolist()}, "
            f"width={self.width}, height={self.height})"
        )

    @property
    def max_angle(self) -> float:
        return float(self.theta_max)

    def scaled(self, factor: float) -> OpenCVFisheyeCamera:
        w, h = scaled_size(self.width, self.height, factor, "OpenCVFisheyeCamera.scaled")
        return OpenCVFisheyeCamera(_scaled_K(self.K, factor), self.dist, w, h)

    def _project_block(self, points: np.ndarray, out: np.ndarray) -> None:
        n = len(points)
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        rr, theta, t = np.empty(n), np.empty(n), np.empty(n)
        np.multiply(x, x, out=rr)
        np.multiply(y, y, out=t)
        rr += t
        np.sqrt(rr, out=rr)
        np.arctan2(rr, z, out=theta)  # = atan(r) in front of the camera
        invalid = ~((theta < self.theta_max) & (z > 0))
        np.multiply(theta, theta, out=t)
        scale = horner(t, self._radial.coeffs, np.empty(n))
        scale *= theta  # theta_d
        np.maximum(rr, _TINY, out=rr)
        scale /= rr  # theta_d / |(x, y)| = (theta_d / r) / z
        u, v = out[:, 0], out[:, 1]
        np.multiply(x, scale, out=u)
        u *= self._fx
        u += self._cx
        np.multiply(y, scale, out=v)
        v *= self._fy
        v += self._cy
        np.copyto(u, np.nan, where=invalid)
        np.copyto(v, np.nan, where=invalid)

    def _unproject_block(self, pixels: np.ndarray, out: np.ndarray) -> None:
        da = (pixels[:, 0] - self._cx) / self._fx
        db = (pixels[:, 1] - self._cy) / self._fy
        theta_d = np.hypot(da, db)
        theta = self._radial.inverse(theta_d)
        s = np.sin(theta) / np.maximum(theta_d, _TINY)
        np.multiply(da, s, out=out[:, 0])
        np.multiply(db, s, out=out[:, 1])
        np.cos(theta, out=out[:, 2])
