"""The top-down 2D pose-estimator interface the ``poses_2d`` stage runs inside each person box."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from eh_core.capture.manifest import ClipManifest

NUM_KEYPOINTS = 17  # COCO-17 throughout the pipeline


@runtime_checkable
class PoseEstimator2D(Protocol):
    """Anything that puts COCO-17 keypoints into given person boxes.

    ``estimate`` gets the clip and N boxes (``views`` (N,) str, ``frames`` (N,) int, ``boxes``
    (N, 4) ``[x0, y0, x1, y1]`` project pixels) and returns (N, 17, 3) ``x, y, confidence``
    rows aligned with the boxes; a box it has no answer for is all NaN with confidence 0.
    """

    source: str

    def estimate(self, manifest: ClipManifest, views: np.ndarray, frames: np.ndarray,
                 boxes: np.ndarray) -> np.ndarray:
        ...


def empty_keypoints(n: int) -> np.ndarray:
    """(n, 17, 3) 'no answer': NaN positions, confidence 0."""
    out = np.full((n, NUM_KEYPOINTS, 3), np.nan)
    out[..., 2] = 0.0
    return out
