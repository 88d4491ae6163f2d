"""COCO-17 limbs, left/right limb pairs, and skeleton metrics (limb lengths, MPJPE, PCP).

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


def mpjpe(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Mean per-joint position error over the joints finite in both ``(..., 3)`` arrays, in the
    arrays' unit. NaN if there is none."""
    error = np.linalg.norm(np.asarray(predicted, float) - np.asarray(truth, float), axis=-1)
    error = error[np.isfinite(error)]
    return float(error.mean()) if error.size else float("nan")


def pcp(predicted: np.ndarray, truth: np.ndarray, parts: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Percentage of Correct Parts, per part (Belagiannis et al.'s multi-view definition).

    predicted, truth: (P, J, 3) poses (one row per annotated person-frame), NaN for missing.
    parts: (B, 2) joint indices. A part is correct when the mean distance of its two end points
    to the ground truth is at most ``alpha`` times its true length; a part the prediction misses
    (NaN) counts as wrong. Returns (B,) fractions over the person-frames where the true part
    exists."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    parts = np.asarray(parts, dtype=int)
    start_error = np.linalg.norm(predicted[:, parts[:, 0]] - truth[:, parts[:, 0]], axis=-1)
    end_error = np.linalg.norm(predicted[:, parts[:, 1]] - truth[:, parts[:, 1]], axis=-1)
    length = np.linalg.norm(truth[:, parts[:, 0]] - truth[:, parts[:, 1]], axis=-1)
    exists = np.isfinite(length)
    with np.errstate(invalid="ignore"):
        correct = np.nan_to_num((start_error + end_error) / 2, nan=np.inf) <= alpha * length
    with np.errstate(invalid="ignore", divide="ignore"):
        return (correct & exists).sum(0) / exists.sum(0)


def walking_skeleton(num_frames: int, fps: float = 30.0, speed_mps: float = 1.2,
                     cadence_hz: float = 0.9) -> np.ndarray:
    """A rigid COCO-17 skeleton walking on a gently curving path: ``(T, 17, 3)`` metres, z up.

    Synthetic ground truth for the refinement's tests and benchmark: every limb keeps exactly
    its length and left equals right, so limb-length variation and asymmetry after refinement
    are pure error. Legs and arms swing in the body's sagittal plane at ``cadence_hz`` strides
    per second (knees bend in the swing phase), the pelvis bobs 2 cm, the heading drifts."""
    t = np.arange(num_frames) / fps
    phase = 2 * np.pi * cadence_hz * t
    heading = 0.4 * np.sin(2 * np.pi * 0.05 * t)
    step = speed_mps / fps
    path = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], 1) * step, axis=0)
    forward = np.stack([np.cos(heading), np.sin(heading), np.zeros_like(t)], 1)  # (T, 3)
    left = np.stack([-np.sin(heading), np.cos(heading), np.zeros_like(t)], 1)
    up = np.array([0.0, 0.0, 1.0])
    pelvis = np.concatenate([path, (0.95 + 0.02 * np.cos(2 * phase))[:, None]], axis=1)

    def along(angle):  # unit vector in the sagittal plane, angle from straight down, forward positive
        return np.cos(angle)[:, None] * -up + np.sin(angle)[:, None] * forward

    joints = np.zeros((num_frames, NUM_JOINTS, 3))
    lateral = {"left": 1.0, "right": -1.0}
    for side, sign in lateral.items():
        offset = 0.0 if side == "left" else np.pi
        hip = pelvis + sign * 0.10 * left
        swing = 0.45 * np.sin(phase + offset)
        knee_bend = 0.7 * np.clip(np.sin(phase + offset + np.pi / 2), 0, None)
        knee = hip + 0.45 * along(swing)
        ankle = knee + 0.43 * along(swing - knee_bend)
        shoulder = pelvis + 0.50 * up + sign * 0.18 * left
        arm_swing = -0.35 * np.sin(phase + offset)
        elbow = shoulder + 0.30 * along(arm_swing)
        wrist = elbow + 0.27 * along(arm_swing + 0.3 + 0.2 * np.sin(phase + offset) ** 2)
        for name, value in (("hip", hip), ("knee", knee), ("ankle", ankle), ("shoulder", shoulder),
                            ("elbow", elbow), ("wrist", wrist)):
            joints[:, _J[f"{side}_{name}"]] = value
    head = pelvis + 0.66 * up
    joints[:, _J["nose"]] = head + 0.10 * forward
    for side, sign in lateral.items():
        joints[:, _J[f"{side}_eye"]] = head + 0.07 * forward + 0.04 * up + sign * 0.03 * left
        joints[:, _J[f"{side}_ear"]] = head - 0.02 * forward + 0.02 * up + sign * 0.075 * left
    return joints


def corrupt_track(truth: np.ndarray, seed: int = 0, noise_m: float = 0.015, outlier_rate: float = 0.05,
                  gap_rate: float = 0.08) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulation-like errors on a ``(T, J, 3)`` track, for the refinement's tests and benchmark:
    Gaussian noise (``noise_m``), outliers 20-50 cm off (``outlier_rate`` of the joints) and joints
    missing in 3-20 frame gaps (``gap_rate``). Returns the observations (NaN = missing), the
    outlier mask (T, J) (outliers not in a gap) and the gap mask (T, J)."""
    rng = np.random.default_rng(seed)
    T, J = truth.shape[:2]
    observed = truth + rng.normal(0.0, noise_m, truth.shape)
    outlier = rng.random((T, J)) < outlier_rate
    offset = rng.normal(size=(outlier.sum(), 3))
    offset *= (rng.uniform(0.2, 0.5, outlier.sum()) / np.linalg.norm(offset, axis=1))[:, None]
    observed[outlier] += offset
    gap = np.zeros((T, J), bool)
    while gap.mean() < gap_rate:
        j, t0 = rng.integers(J), rng.integers(T)
        gap[t0 : t0 + rng.integers(3, 21), j] = True
    observed[gap] = np.nan
    return observed, outlier & ~gap, gap
