"""Common base of the camera models: batching, chunking, the image rectangle, rescaling.

Conventions (``../shared/DESIGN.md``): camera frame OpenCV (x right, y down, z forward); pixel
(0, 0) is the centre of the top-left pixel, so an image of ``width x height`` covers
``[-0.5, width - 0.5] x [-0.5, height - 0.5]``.

Every model works on blocks of at most ``CHUNK`` points with preallocated scratch arrays: a
block of float64 temporaries stays in the CPU cache, which is what makes plain numpy reach
tens of millions of projections per second (see ``benchmarks/cameras.py``).
"""

from __future__ import annotations

import abc
from typing import TypeVar

import numpy as np

# Points per block. 16k float64 = 128 KiB per temporary; ~15 temporaries stay in L2.
CHUNK = 16384

M = TypeVar("M", bound="CameraModel")


def as_batch(values: np.ndarray, dim: int, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """``(..., dim)`` array-like -> (``(N, dim)`` C-contiguous float64, leading batch shape)."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] != dim:
        raise ValueError(f"{what} must have shape (..., {dim}), got {array.shape}")
    batch = array.shape[:-1]
    return np.ascontiguousarray(array.reshape(-1, dim)), batch


def intrinsic_matrix(K: np.ndarray, what: str) -> np.ndarray:
    """Validate a 3x3 ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew) and return it as float64."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{what}: K must be 3x3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"{what}: K has non-finite entries: {K.tolist()}")
    if K[0, 1] != 0 or K[1, 0] != 0 or np.any(K[2] != (0, 0, 1)):
        raise ValueError(f"{what}: K must be [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew), got {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{what}: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    return K


def image_size(width: int, height: int, what: str) -> tuple[int, int]:
    if int(width) != width or int(height) != height or width <= 0 or height <= 0:
        raise ValueError(f"{what}: image size must be positive integers, got {width}x{height}")
    return int(width), int(height)


def scaled_size(width: int, height: int, factor: float, what: str) -> tuple[int, int]:
    """Image size times ``factor``; refuses a factor that does not give whole pixels."""
    if not factor > 0:
        raise ValueError(f"{what}: scale factor must be positive, got {factor}")
    w, h = width * factor, height * factor
    if abs(w - round(w)) > 1e-9 or abs(h - round(h)) > 1e-9:
        raise ValueError(
            f"{what}: {width}x{height} times {factor} is {w}x{h}, not whole pixels; pick a factor "
            "that divides the image size"
        )
    return round(w), round(h)


def scaled_principal_point(c: float, factor: float) -> float:
    """Principal point after resizing by ``factor`` (pixel centres at integers: the image edge
    -0.5 stays the edge)."""
    return (c + 0.5) * factor - 0.5


class CameraModel(abc.ABC):
    """A camera intrinsic model: camera-frame points <-> pixels, vectorized over any batch shape.

    Subclasses implement ``_project_block`` and ``_unproject_block`` on ``(n, 3)`` / ``(n, 2)``
    blocks of at most ``CHUNK`` rows and ``max_angle``; everything else is shared.
    """

    width: int
    height: int

    # ------------------------------------------------------------------ public API
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """``(..., 3)`` points in the OpenCV camera frame -> ``(..., 2)`` pixels.

        NaN for points behind the camera (``z <= 0``), outside the model's valid field of view
        (``max_angle``), or with NaN coordinates. Pixels outside the image are returned as they
        are (use ``is_in_image``).
        """
        points, batch = as_batch(points_cam, 3, f"{type(self).__name__}.project: points_cam")
        out = np.empty((len(points), 2))
        self._blocks(self._project_block, points, out)
        return out.reshape(*batch, 2)

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """``(..., 2)`` pixels -> ``(..., 3)`` unit rays in the camera frame (``z > 0``).

        NaN for pixels the model cannot invert (outside its valid field of view) or NaN input.
        Pixels outside the image rectangle are unprojected all the same when the model covers them.
        """
        pix, batch = as_batch(pixels, 2, f"{type(self).__name__}.unproject: pixels")
        out = np.empty((len(pix), 3))
        self._blocks(self._unproject_block, pix, out)
        return out.reshape(*batch, 3)

    def is_in_image(self, pixels: np.ndarray) -> np.ndarray:
        """``(..., 2)`` pixels -> ``(...)`` bool: inside ``[-0.5, W-0.5] x [-0.5, H-0.5]`` (False for NaN)."""
        pix = np.asarray(pixels, dtype=np.float64)
        u, v = pix[..., 0], pix[..., 1]
        return (u >= -0.5) & (u <= self.width - 0.5) & (v >= -0.5) & (v <= self.height - 0.5)

    @property
    @abc.abstractmethod
    def max_angle(self) -> float:
        """Largest angle (radians) between a ray and the optical axis that the model projects;
        rays at or beyond it project to NaN. At most pi/2 (points must be in front)."""

    @abc.abstractmethod
    def scaled(self: M, factor: float) -> M:
        """The same lens at an image resized by ``factor`` (e.g. 0.25 for quarter resolution)."""

    def pixel_grid(self, step: float = 1.0) -> np.ndarray:
        """``(H', W', 2)`` pixel centres every ``step`` pixels over the image (a test/benchmark helper)."""
        u = np.arange(0.0, self.width, step)
        v = np.arange(0.0, self.height, step)
        return np.stack(np.meshgrid(u, v), axis=-1)

    # ------------------------------------------------------------------ blocks
    @staticmethod
    def _blocks(fn, src: np.ndarray, out: np.ndarray) -> None:
        # Division by z = 0 and NaN input are expected here; they end up as NaN by design.
        with np.errstate(all="ignore"):
            for start in range(0, len(src), CHUNK):
                fn(src[start : start + CHUNK], out[start : start + CHUNK])

    @abc.abstractmethod
    def _project_block(self, points: np.ndarray, out: np.ndarray) -> None:
        """``points`` (n, 3) -> ``out`` (n, 2), n <= CHUNK."""

    @abc.abstractmethod
    def _unproject_block(self, pixels: np.ndarray, out: np.ndarray) -> None:
        """``pixels`` (n, 2) -> ``out`` (n, 3) unit rays, n <= CHUNK."""


def normalize_rays(x: np.ndarray, y: np.ndarray, z: np.ndarray, out: np.ndarray) -> None:
    """``out[:, :] = (x, y, z) / |(x, y, z)|`` (NaN stays NaN)."""
    norm = np.sqrt(x * x + y * y + z * z)
    np.divide(x, norm, out=out[:, 0])
    np.divide(y, norm, out=out[:, 1])
    np.divide(z, norm, out=out[:, 2])
