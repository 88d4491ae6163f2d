"""``poses_3d`` / ``poses_3d_refined`` against a synthetic clip's ``gt/joints3d.parquet``.

Rows are paired by (person id, frame): boxes_2d person ids are wearer ids, the same ids as the
ground truth's ``person_id``. MPJPE is the mean Euclidean joint error in metres. The joints live
in the estimate's world (camera_poses'); ``world_to_gt`` (a Similarity, from
``eh_core.evaluation.camera_poses.world_to_ground_truth``) maps them into gt's first — without it
they are compared as they are, which is right only for gt camera poses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.capture.groundtruth import GTJoints3D, read_product_file


def _gt_joints(person: np.ndarray, frame: np.ndarray, gt_capture_dir: Path, truth: tuple | None = None) -> np.ndarray:
    """(N, 17, 3) ground-truth joints of the (person, frame) rows; NaN where gt has none.
    ``truth``: (person (M,), frame (M,), joints (M, 17, 3)) instead of ``gt/joints3d.parquet``."""
    if truth is None:
        gt = read_product_file(Path(gt_capture_dir) / "gt" / "joints3d.parquet", GTJoints3D)
        truth = (gt.person_id, gt.frame, gt.joints)
    t_person, t_frame, t_joints = truth
    index = {(int(p), int(f)): i for i, (p, f) in enumerate(zip(t_person, t_frame))}
    out = np.full((len(person), 17, 3), np.nan)
    for i, key in enumerate(zip(np.asarray(person).tolist(), np.asarray(frame).tolist())):
        j = index.get((int(key[0]), int(key[1])))
        if j is not None:
            out[i] = t_joints[j]
    return out


def joint_errors_m(joints: np.ndarray, person: np.ndarray, frame: np.ndarray, gt_capture_dir: Path,
                   truth: tuple | None = None) -> np.ndarray:
    """(N, 17) Euclidean error of each joint against gt (NaN where either side is missing)."""
    reference = _gt_joints(np.asarray(person), np.asarray(frame), gt_capture_dir, truth)
    return np.linalg.norm(np.asarray(joints, float) - reference, axis=2)


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _in_gt_world(joints: np.ndarray, world_to_gt) -> np.ndarray:
    return np.asarray(joints, float) if world_to_gt is None else world_to_gt.apply(np.asarray(joints, float))


def evaluate_poses_3d(poses3d, gt_capture_dir: Path, world_to_gt=None, truth: tuple | None = None) -> dict[str, float]:
    """Keys: ``mpjpe_m`` (valid joints), ``poses3d_valid_fraction`` (valid joints / gt joints of
    the product's rows), ``mpjpe_median_m``. ``truth``: see ``_gt_joints``."""
    joints = _in_gt_world(np.where(poses3d.valid[..., None], poses3d.joints, np.nan), world_to_gt)
    err = joint_errors_m(joints, poses3d.person, poses3d.frame, gt_capture_dir, truth)
    has_gt = np.isfinite(_gt_joints(poses3d.person, poses3d.frame, gt_capture_dir, truth)).all(axis=2)
    finite = err[np.isfinite(err)]
    return {
        "mpjpe_m": _mean(err),
        "mpjpe_median_m": float(np.median(finite)) if finite.size else float("nan"),
        "poses3d_valid_fraction": float((poses3d.valid & has_gt).sum() / has_gt.sum()) if has_gt.any() else float("nan"),
    }


def evaluate_poses_3d_refined(refined, gt_capture_dir: Path, world_to_gt=None,
                              truth: tuple | None = None) -> dict[str, float]:
    """Keys: ``mpjpe_refined_m`` over the joints poses_3d had (``observed``: the same joints as
    ``mpjpe_m``, so the two compare), ``mpjpe_refined_all_m`` over every refined joint (gaps
    filled by the refinement included)."""
    err = joint_errors_m(_in_gt_world(refined.joints, world_to_gt), refined.person, refined.frame, gt_capture_dir,
                         truth)
    return {"mpjpe_refined_m": _mean(np.where(refined.observed, err, np.nan)), "mpjpe_refined_all_m": _mean(err)}


EVALUATORS = {"poses_3d": evaluate_poses_3d, "poses_3d_refined": evaluate_poses_3d_refined}


def product_classes() -> dict[str, type]:
    from eh_core.poses import Poses3D, Poses3DRefined

    return {"poses_3d": Poses3D, "poses_3d_refined": Poses3DRefined}
