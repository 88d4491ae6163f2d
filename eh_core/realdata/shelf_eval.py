"""Shelf's evaluation (Belagiannis et al., CVPR 2014) for COCO-17 estimates, and the multi-view
people of the HRNet predictions shipped with mmpose's Shelf excerpt.

``shelf14_from_coco17``: COCO-17 has no head top or bottom, Shelf has no face points, so the two
Shelf head joints are built from COCO's ears (eyes where an ear pair is missing) and shoulders —
the construction most Shelf evaluations of COCO detectors use (e.g. VoxelPose's):
``head_centre`` = mid-ears, ``bottom_head`` = halfway between mid-shoulders and ``head_centre``
(the chin / upper neck), ``top_head`` = ``bottom_head`` mirrored through ``head_centre``. The other
twelve joints are COCO's own (``eh_core.realdata.skeletons.SHELF14_FROM_COCO17``).

``pcp``: Shelf's percentage of correct parts. A part is correct when the mean of its two endpoint
errors is at most ``alpha`` (0.5) times its true length. Ten parts: lower and upper legs, upper and
lower arms, the head (bottom_head - top_head) and the torso (hip centre - bottom_head).

``triangulate_people``: the predictions come per view without identities; detections of the same
person are grouped by two-view triangulation (a pair belongs together when its joints reproject
within a few pixels), then each group is RANSAC-triangulated (``eh_core.triangulation``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.realdata.skeletons import COCO17, SHELF14, SHELF14_FROM_COCO17, remap
from eh_core.triangulation import triangulate

PCP_ALPHA = 0.5  # Shelf's standard threshold (fraction of the true part length)

_S = {name: i for i, name in enumerate(SHELF14)}
_C = {name: i for i, name in enumerate(COCO17)}
# The nine parts between two Shelf joints; the torso (hip centre - bottom_head) is the tenth.
_JOINT_PARTS = (
    ("right_lower_leg", "right_ankle", "right_knee"), ("right_upper_leg", "right_knee", "right_hip"),
    ("left_upper_leg", "left_hip", "left_knee"), ("left_lower_leg", "left_knee", "left_ankle"),
    ("right_lower_arm", "right_wrist", "right_elbow"), ("right_upper_arm", "right_elbow", "right_shoulder"),
    ("left_upper_arm", "left_shoulder", "left_elbow"), ("left_lower_arm", "left_elbow", "left_wrist"),
    ("head", "bottom_head", "top_head"),
)
SHELF_PARTS = tuple(name for name, _, _ in _JOINT_PARTS) + ("torso",)


def shelf14_from_coco17(coco: np.ndarray) -> np.ndarray:
    """``(..., 17, D)`` COCO-17 joints (pixels or metres; NaN = missing) -> ``(..., 14, D)`` Shelf
    joints, the head joints built from ears / eyes and shoulders (module doc)."""
    coco = np.asarray(coco, dtype=np.float64)
    if coco.shape[-2] != len(COCO17):
        raise ValueError(f"shelf14_from_coco17: expected (..., 17, D) joints, got shape {coco.shape}")
    out = remap(coco, SHELF14_FROM_COCO17)
    ears = 0.5 * (coco[..., _C["left_ear"], :] + coco[..., _C["right_ear"], :])
    eyes = 0.5 * (coco[..., _C["left_eye"], :] + coco[..., _C["right_eye"], :])
    head_centre = np.where(np.isfinite(ears), ears, eyes)
    shoulders = 0.5 * (coco[..., _C["left_shoulder"], :] + coco[..., _C["right_shoulder"], :])
    bottom = 0.5 * (shoulders + head_centre)
    out[..., _S["bottom_head"], :] = bottom
    out[..., _S["top_head"], :] = 2.0 * head_centre - bottom
    return out


def _part_endpoints(joints: np.ndarray) -> np.ndarray:
    """``(..., 14, 3)`` Shelf joints -> ``(..., 10, 2, 3)`` the two ends of each SHELF_PARTS part."""
    a = [_S[first] for _, first, _ in _JOINT_PARTS]
    b = [_S[second] for _, _, second in _JOINT_PARTS]
    ends = np.stack([joints[..., a, :], joints[..., b, :]], axis=-2)  # (..., 9, 2, 3)
    hip_centre = 0.5 * (joints[..., _S["left_hip"], :] + joints[..., _S["right_hip"], :])
    torso = np.stack([hip_centre, joints[..., _S["bottom_head"], :]], axis=-2)[..., None, :, :]
    return np.concatenate([ends, torso], axis=-3)


def pcp(estimate: np.ndarray, truth: np.ndarray, alpha: float = PCP_ALPHA) -> np.ndarray:
    """``(..., 10)`` bool: each SHELF_PARTS part of ``estimate`` (..., 14, 3) is correct against
    ``truth`` (..., 14, 3), Shelf's rule. A part with a missing (NaN) estimated end is wrong."""
    est, gt = _part_endpoints(np.asarray(estimate, float)), _part_endpoints(np.asarray(truth, float))
    if not np.isfinite(gt).all():
        raise ValueError("pcp: truth must be finite (evaluate annotated actors only)")
    error = np.linalg.norm(est - gt, axis=-1).mean(axis=-1)  # (..., 10)
    length = np.linalg.norm(gt[..., 0, :] - gt[..., 1, :], axis=-1)
    return np.nan_to_num(error, nan=np.inf) <= alpha * length


def part_lengths(joints: np.ndarray) -> np.ndarray:
    """``(..., 10)`` length (metres) of each SHELF_PARTS part of (..., 14, 3) Shelf joints."""
    ends = _part_endpoints(np.asarray(joints, float))
    return np.linalg.norm(ends[..., 0, :] - ends[..., 1, :], axis=-1)


def mpjpe_m(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``(...,)`` mean joint error (metres) of (..., J, 3) against (..., J, 3) over the joints
    both have (NaN where none)."""
    error = np.linalg.norm(np.asarray(estimate, float) - np.asarray(truth, float), axis=-1)
    finite = np.isfinite(error)
    with np.errstate(invalid="ignore"):
        return np.where(finite.any(-1), np.nansum(error, -1) / finite.sum(-1), np.nan)


@dataclasses.dataclass(frozen=True)
class MultiViewPerson:
    """One person triangulated from unlabelled per-view detections.

    detections             {camera index: detection index} the views grouped into this person
    joints                 (17, 3) COCO-17 world points, metres (NaN where not valid)
    valid                  (17,) at least two inlier views
    num_inlier_views       (17,) inlier views per joint
    reprojection_error_px  (17,) mean over the inlier views (NaN where not valid)
    """

    detections: dict
    joints: np.ndarray
    valid: np.ndarray
    num_inlier_views: np.ndarray
    reprojection_error_px: np.ndarray


def triangulate_people(detections: list[np.ndarray], cameras: list, *, min_score: float = 0.3,
                       pair_threshold_px: float = 15.0, min_joints: int = 8,
                       inlier_threshold_px: float = 20.0) -> list[MultiViewPerson]:
    """People of one frame from per-view COCO-17 detections without identities.

    detections: C arrays (P_c, 17, 3) of ``x, y, score`` (distorted pixels), one per camera;
    cameras: the C PosedCameras. A keypoint counts when its score >= ``min_score``. Two detections
    of different views are the same person when at least ``min_joints`` joints confident in both
    triangulate with a median reprojection error <= ``pair_threshold_px``; pairs join greedily,
    best first, one detection per view and person. Groups of two or more views are then
    RANSAC-triangulated (``inlier_threshold_px``). Returned by decreasing number of views.
    """
    if len(detections) != len(cameras):
        raise ValueError(f"triangulate_people: {len(detections)} detection arrays for {len(cameras)} cameras")
    dets = [np.asarray(d, float).reshape(-1, 17, 3) for d in detections]
    candidates = []  # (median reprojection px, camera a, detection i, camera b, detection j)
    for a in range(len(dets)):
        for b in range(a + 1, len(dets)):
            if len(dets[a]) == 0 or len(dets[b]) == 0:
                continue
            candidates += _pair_scores(dets[a], dets[b], cameras[a], cameras[b], a, b, min_score, min_joints)
    owner: dict[tuple[int, int], int] = {}
    groups: list[dict[int, int]] = []
    for score, a, i, b, j in sorted(candidates):
        if score > pair_threshold_px:
            break
        ga, gb = owner.get((a, i)), owner.get((b, j))
        if ga is None and gb is None:
            groups.append({a: i, b: j})
            owner[a, i] = owner[b, j] = len(groups) - 1
        elif gb is None and b not in groups[ga]:
            groups[ga][b] = j
            owner[b, j] = ga
        elif ga is None and gb is not None and a not in groups[gb]:
            groups[gb][a] = i
            owner[a, i] = gb
    people = [_triangulate_group(g, dets, cameras, min_score, inlier_threshold_px) for g in groups]
    return sorted(people, key=lambda p: -len(p.detections))


def _pair_scores(da, db, cam_a, cam_b, a, b, min_score, min_joints):
    """Median two-view reprojection error of every detection pair of two views (DLT)."""
    Pa, Pb = len(da), len(db)
    xa = np.repeat(da[:, None], Pb, axis=1).reshape(-1, 3)  # (Pa * Pb * 17, 3)
    xb = np.repeat(db[None], Pa, axis=0).reshape(-1, 3)
    both = (xa[:, 2] >= min_score) & (xb[:, 2] >= min_score)
    points = np.stack([xa[:, :2], xb[:, :2]])
    conf = np.stack([both, both]).astype(float)
    result = triangulate(points, [cam_a, cam_b], conf, method="dlt", min_views=2, refine_iterations=1)
    error = np.where(result.valid, result.reprojection_error_px, np.nan).reshape(Pa, Pb, 17)
    out = []
    for i in range(Pa):
        for j in range(Pb):
            e = error[i, j][np.isfinite(error[i, j])]
            if e.size >= min_joints:
                out.append((float(np.median(e)), a, i, b, j))
    return out


def _triangulate_group(group, dets, cameras, min_score, inlier_threshold_px) -> MultiViewPerson:
    C = len(cameras)
    points = np.full((C, 17, 2), np.nan)
    conf = np.zeros((C, 17))
    for c, i in group.items():
        points[c] = dets[c][i, :, :2]
        conf[c] = np.where(dets[c][i, :, 2] >= min_score, dets[c][i, :, 2], 0.0)
    result = triangulate(points, cameras, conf, inlier_threshold_px=inlier_threshold_px, min_views=2)
    return MultiViewPerson(detections=dict(sorted(group.items())), joints=result.points3d, valid=result.valid,
                           num_inlier_views=result.inliers.sum(0), reprojection_error_px=result.reprojection_error_px)
