"""SORT: Simple Online and Realtime Tracking (Bewley et al., ICIP 2016), 2D boxes only.

Per frame: predict every track with its KF-2D, match detections by IoU (one assignment),
update the matched tracks, start a track from every unmatched detection, drop tracks unseen
for more than ``max_age`` frames. A track is reported in a frame only when it was matched in
it and has ``min_hits`` consecutive matches (or the run is still in its first ``min_hits``
frames), as in abewley/sort ``Sort.update``; its box is the filter's posterior.

Given each frame's ``camera`` (an ego view's posed camera; the ego-motion setting of
``EgoTrackingConfig``), the predicted boxes are first moved by the camera's rotation since the
previous frame (:func:`eh_core.tracking.ego_motion.follow_camera`, rotation only: SORT has no
roots), the same camera-motion compensation the 3D trackers get; without a camera nothing changes.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.cameras import PosedCamera
from eh_core.tracking.association import association_cost, linear_assignment
from eh_core.tracking.ego_motion import follow_camera
from eh_core.tracking.track import FrameTracks, Track, check_detections


@dataclasses.dataclass(frozen=True)
class SortConfig:
    """SORT settings; defaults from abewley/sort (``sort.py`` argument defaults, as in the paper)."""

    max_age: int = 1
    """Frames a track survives without a matched detection (abewley/sort ``--max_age 1``)."""
    min_hits: int = 3
    """Consecutive matches before a track is reported (abewley/sort ``--min_hits 3``)."""
    iou_threshold: float = 0.3
    """Minimum IoU of a match (abewley/sort ``--iou_threshold 0.3``)."""
    min_score: float | None = None
    """Detections scoring below are ignored. None: all (SORT takes the detections it is given;
    its benchmark inputs were thresholded beforehand)."""
    motion: str = "kalman"
    """Box motion model: ``"kalman"`` (SORT's KF-2D) or ``"static"`` (none; ablation only)."""
    ego_motion_std_px: float = 10.0
    """With a ``camera``: uncertainty (pixels) of a centre moved with the camera's rotation, added to
    the KF-2D's centre variance (ByteTrackConfig's value). Project setting."""


class SortTracker:
    """Online SORT; call :meth:`update` once per frame, in order, frames without detections too."""

    def __init__(self, config: SortConfig | None = None) -> None:
        self.config = config or SortConfig()
        self.tracks: list[Track] = []
        self.frame = 0
        self._next_id = 1
        self._camera: PosedCamera | None = None  # the previous frame's camera (ego motion)

    def update(self, boxes_ltwh: np.ndarray, scores: np.ndarray, camera: PosedCamera | None = None) -> FrameTracks:
        """One frame's detections, boxes (N, 4) ``ltwh`` and scores (N,) -> reported tracks.
        ``camera``: this frame's posed camera; with it the predictions follow the camera's rotation."""
        c = self.config
        boxes, scores, _ = check_detections(boxes_ltwh, scores)
        if c.min_score is not None:
            keep = scores >= c.min_score
            boxes, scores = boxes[keep], scores[keep]
        self.frame += 1
        for track in self.tracks:
            track.predict()
            if track.time_since_update > 0:
                track.hit_streak = 0
            track.time_since_update += 1
        self.tracks = [t for t in self.tracks if np.all(np.isfinite(t.box_ltwh))]  # collapsed boxes
        if camera is not None:
            follow_camera(self.tracks, camera, self._camera, reanchor=False, rotate=True,
                          centre_std_px=c.ego_motion_std_px)
            self._camera = camera

        predicted = np.array([t.box_ltwh for t in self.tracks]).reshape(-1, 4)
        cost = association_cost(predicted, boxes, min_iou=c.iou_threshold)
        matches, _, unmatched = linear_assignment(cost, max_cost=1.0 - c.iou_threshold)
        for i, j in matches:
            track = self.tracks[i]
            track.update(boxes[j], scores[j], self.frame)
            track.time_since_update = 0
            track.hit_streak += 1
        for j in unmatched:
            self.tracks.append(Track.start(self._next_id, boxes[j], scores[j], self.frame, motion=c.motion))
            self._next_id += 1

        reported = [
            t for t in self.tracks
            if t.time_since_update < 1 and (t.hit_streak >= c.min_hits or self.frame <= c.min_hits)
        ]
        self.tracks = [t for t in self.tracks if t.time_since_update <= c.max_age]
        return FrameTracks.from_tracks(reported)
