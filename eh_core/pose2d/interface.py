"""The top-down 2D pose-estimator interface the ``poses_2d`` stage runs inside each person box."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.manifest import ClipManifest
from eh_core.progress import track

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


def estimate_clip(estimate_image: Callable[[np.ndarray, np.ndarray], np.ndarray], manifest: ClipManifest,
                  views: np.ndarray, frames: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Run an image estimator over N boxes of a clip, reading each image once.

    ``estimate_image``: ((H, W, 3) BGR, (M, 4) boxes) -> (M, 17, 3). ``views`` (N,), ``frames``
    (N,), ``boxes`` (N, 4) project pixels -> (N, 17, 3). Raises ValueError for a view the manifest
    lacks, CaptureFormatError naming an image that does not decode."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    out = empty_keypoints(len(boxes))
    image_dir = {str(v): str(d) for v, d in zip(manifest.view, manifest.image_dir)}
    groups: dict[tuple[str, int], list[int]] = {}
    for i, key in enumerate(zip(np.asarray(views).tolist(), np.asarray(frames).tolist())):
        groups.setdefault((str(key[0]), int(key[1])), []).append(i)
    for (view, frame), rows in track(groups.items(), "2D pose (images)", total=len(groups)):
        if view not in image_dir:
            raise ValueError(f"pose estimator: view {view!r} is not in the clip manifest of {manifest.root}")
        path = Path(manifest.root) / image_dir[view] / f"{frame:05d}.jpg"
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise CaptureFormatError(path, "cannot be read as an image")
        out[rows] = estimate_image(image, boxes[rows])
    return out
