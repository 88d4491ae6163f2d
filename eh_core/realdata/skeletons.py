"""Joint orders of the real datasets and their tables into COCO-17 (the pipeline's skeleton).

A table ``A_FROM_B`` has one entry per joint of skeleton A: the index of the same joint in
skeleton B, or -1 where B has no such joint. ``remap(joints, table)`` applies one.
"""

from __future__ import annotations

import numpy as np

COCO17 = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)

# Shelf / Campus (Belagiannis et al.), the order of actorsGT.mat.
SHELF14 = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
    "bottom_head", "top_head",
)

# CMU Panoptic ``joints19`` (hdPose3d_stage1_coco19).
PANOPTIC19 = (
    "neck", "nose", "body_center",
    "left_shoulder", "left_elbow", "left_wrist", "left_hip", "left_knee", "left_ankle",
    "right_shoulder", "right_elbow", "right_wrist", "right_hip", "right_knee", "right_ankle",
    "left_eye", "left_ear", "right_eye", "right_ear",
)


def _table(target: tuple[str, ...], source: tuple[str, ...]) -> np.ndarray:
    table = np.array([source.index(name) if name in source else -1 for name in target])
    table.flags.writeable = False
    return table


COCO17_FROM_SHELF14 = _table(COCO17, SHELF14)  # the five face joints are -1
SHELF14_FROM_COCO17 = _table(SHELF14, COCO17)  # bottom_head, top_head are -1
COCO17_FROM_PANOPTIC19 = _table(COCO17, PANOPTIC19)  # all 17 present
PANOPTIC19_FROM_COCO17 = _table(PANOPTIC19, COCO17)  # neck, body_center are -1


def remap(joints: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``(..., J_source, D)`` -> ``(..., J_target, D)``; joints the source lacks are NaN."""
    joints = np.asarray(joints, dtype=np.float64)
    out = joints[..., np.maximum(table, 0), :].copy()
    out[..., table < 0, :] = np.nan
    return out
