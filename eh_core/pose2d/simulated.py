"""The keypoints a capture ships in ``estimates/keypoints2d.parquet`` (a simulated top-down
estimator for synthetic clips), answered per requested box.

The stored rows are keyed by the box the simulator was given (the person's visible box), not by
person, so each requested box takes the stored row of the same view and frame it overlaps most
(Hungarian on IoU, pairs >= ``min_iou``), as a real top-down network run on that box would
return that person's skeleton. Requested boxes with no partner get no keypoints.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.boxes import match_boxes
from eh_core.capture.estimates import read_keypoints2d
from eh_core.capture.manifest import ClipManifest
from eh_core.pose2d.interface import empty_keypoints

# Boxes_2d boxes are the detector's jittered visible box (IoU ~0.85 with the stored box) or, when
# unmatched, the amodal cylinder projection (larger, IoU ~0.4-0.7); below 0.3 the box is more
# likely someone else's.
DEFAULT_MIN_IOU = 0.3


class SimulatedPoseEstimator:
    """Reads ``<capture>/estimates/keypoints2d.parquet`` (``CaptureFormatError`` naming the file
    when missing or malformed); the capture folder defaults to the manifest's ``root``."""

    def __init__(self, capture_dir: str | Path | None = None, min_iou: float = DEFAULT_MIN_IOU) -> None:
        self.capture_dir = Path(capture_dir) if capture_dir is not None else None
        self.min_iou = float(min_iou)
        self.source = "estimates/keypoints2d.parquet"

    def estimate(self, manifest: ClipManifest, views: np.ndarray, frames: np.ndarray,
                 boxes: np.ndarray) -> np.ndarray:
        stored = read_keypoints2d(self.capture_dir or manifest.root)
        self.source = stored.source
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        out = empty_keypoints(len(boxes))
        groups: dict[tuple[str, int], list[int]] = {}
        for i, key in enumerate(zip(stored.view.tolist(), stored.frame.tolist())):
            groups.setdefault((str(key[0]), int(key[1])), []).append(i)
        wanted: dict[tuple[str, int], list[int]] = {}
        for i, key in enumerate(zip(np.asarray(views).tolist(), np.asarray(frames).tolist())):
            wanted.setdefault((str(key[0]), int(key[1])), []).append(i)
        for key, rows in wanted.items():
            have = np.asarray(groups.get(key, []), dtype=np.int64)
            rows_arr = np.asarray(rows, dtype=np.int64)
            a, b, _ = match_boxes(boxes[rows_arr], stored.box[have].astype(np.float64), self.min_iou)
            out[rows_arr[a]] = stored.keypoints[have[b]].astype(np.float64)
        return out
