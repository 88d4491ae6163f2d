"""COCO-17 limbs, left/right limb pairs, and limb lengths (MPJPE is ``eh_core.metrics.joints``).

Joint names and the tables to other datasets' skeletons live in ``eh_core.realdata.skeletons``
(``COCO17``); this module adds what the 3D-pose refinement and the evaluation need.

The limb set is the one the official EgoHumans refinement constrains (rawalkhirodkar/egohumans,
``egohumans/lib/models/fit_pose3d.py``, ``COCO_SKELETON`` and ``COCO_SKELETON_FLIP_PAIRS``):
the 12 body limbs plus 7 face / neck segments, and 8 left/right pairs.
"""

from __future__ import annotations

import numpy as np

from eh_core.realdata.skeletons import COCO17

NUM_JOINTS = len(COCO17)
_J = {name: i for i, name in enumerate(COCO17)}

# Index of each COCO-17 joint's mirror image (nose stays, left_eye <-> right_eye, ...).
COCO_FLIP = np.array([0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15])

# cocoapi's per-keypoint `sigmas` (the OKS constants as its COCOeval writes them), COCO-17 order.
COCO_OKS_K = np.array([0.26, 0.25, 0.25, 0.35, 0.35, 0.79, 0.79, 0.72, 0.72, 0.62, 0.62, 1.07, 1.07,
                       0.87, 0.87, 0.89, 0.89]) / 10.0
# A top-down estimator's error as a fraction of k_j * sqrt(box area): 0.5 gives an expected OKS of
# exp(-0.5^2) = 0.78 per visible keypoint, an HRNet-W32-class estimator on COCO (AP 0.74-0.76).
HRNET_CLASS_NOISE_SCALE = 0.5


def expected_keypoint_error_px(boxes: np.ndarray, noise_scale: float = HRNET_CLASS_NOISE_SCALE) -> np.ndarray:
    """(N, 17) expected error (pixels, per axis) of each COCO-17 keypoint a top-down estimator finds
    in boxes (N, 4) ``x0, y0, x1, y1``: ``noise_scale * k_j * sqrt(box area)``. OKS normalises a
    keypoint's error by the same scale, which is why an estimator's pixel error grows with the
    person's image size: in metres it is about the same near and far."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
    area = np.clip(boxes[:, 2] - boxes[:, 0], 1.0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 1.0, None)
    return noise_scale * COCO_OKS_K[None, :] * np.sqrt(area)[:, None]

# name -> (joint a, joint b), COCO-17 indices.
COCO17_LIMBS: dict[str, tuple[int, int]] = {
    name: (_J[a], _J[b])
    for name, (a, b) in {
        "left_shin": ("left_knee", "left_ankle"),
        "right_shin": ("right_knee", "right_ankle"),
        "left_thigh": ("left_hip", "left_knee"),
        "right_thigh": ("right_hip", "right_knee"),
        "hips": ("left_hip", "right_hip"),
        "left_flank": ("left_shoulder", "left_hip"),
        "right_flank": ("right_shoulder", "right_hip"),
        "left_upper_arm": ("left_shoulder", "left_elbow"),
        "right_upper_arm": ("right_shoulder", "right_elbow"),
        "shoulders": ("left_shoulder", "right_shoulder"),
        "left_forearm": ("left_elbow", "left_wrist"),
        "right_forearm": ("right_elbow", "right_wrist"),
        "left_eye_nose": ("left_eye", "nose"),
        "right_eye_nose": ("right_eye", "nose"),
        "eyes": ("left_eye", "right_eye"),
        "left_eye_ear": ("left_eye", "left_ear"),
        "right_eye_ear": ("right_eye", "right_ear"),
        "left_ear_shoulder": ("left_ear", "left_shoulder"),
        "right_ear_shoulder": ("right_ear", "right_shoulder"),
    }.items()
}
LIMB_NAMES: tuple[str, ...] = tuple(COCO17_LIMBS)
LIMB_JOINTS = np.array([COCO17_LIMBS[name] for name in LIMB_NAMES], dtype=int)  # (L, 2)
LIMB_JOINTS.flags.writeable = False

# Left/right limbs that should have equal length: (left limb, right limb).
COCO17_SYMMETRIC_PAIRS: tuple[tuple[str, str], ...] = tuple(
    (f"left_{part}", f"right_{part}")
    for part in ("shin", "thigh", "flank", "upper_arm", "forearm", "eye_nose", "eye_ear", "ear_shoulder")
)
SYMMETRIC_LIMB_PAIRS = np.array(
    [(LIMB_NAMES.index(a), LIMB_NAMES.index(b)) for a, b in COCO17_SYMMETRIC_PAIRS], dtype=int
)  # (S, 2) indices into LIMB_NAMES
SYMMETRIC_LIMB_PAIRS.flags.writeable = False


def limb_lengths(poses: np.ndarray, limbs: np.ndarray = LIMB_JOINTS) -> np.ndarray:
    """``(..., J, 3)`` joints -> ``(..., L)`` limb lengths (NaN where a joint is NaN)."""
    poses = np.asarray(poses, dtype=float)
    limbs = np.asarray(limbs, dtype=int)
    return np.linalg.norm(poses[..., limbs[:, 0], :] - poses[..., limbs[:, 1], :], axis=-1)


def limb_length_cov(poses: np.ndarray, limbs: np.ndarray = LIMB_JOINTS) -> np.ndarray:
    """Coefficient of variation over time of each limb's length: ``(T, J, 3)`` -> ``(L,)``
    (std / mean over the frames where both joints exist; NaN for a limb never seen)."""
    lengths = limb_lengths(poses, limbs)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanstd(lengths, axis=0) / np.nanmean(lengths, axis=0)
