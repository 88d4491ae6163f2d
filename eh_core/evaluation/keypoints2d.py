"""``poses_2d`` against reference 2D joints: ``gt/joints2d.parquet`` (visible joints) or the
release's ``processed_data/poses2d`` (joints with a score > 0).

Rows are paired by (view, frame, person id): poses_2d's person ids come from boxes_2d, the
wearer ids the references use. Only kept rows and confident keypoints count.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.capture.groundtruth import GTJoints2D, read_product_file


def evaluate_poses_2d(poses2d, gt_capture_dir: Path, truth: tuple | None = None) -> dict[str, float]:
    """Keys: ``keypoint2d_error_px_mean`` / ``keypoint2d_error_px_median`` (pixel distance of the
    confident keypoints of kept rows to the reference joint), ``keypoint2d_pairs`` (keypoints
    compared). ``truth``: (view (M,), frame (M,), person (M,), joints (M, 17, 2) NaN where not
    visible) instead of ``gt/``."""
    if truth is None:
        gt = read_product_file(Path(gt_capture_dir) / "gt" / "joints2d.parquet", GTJoints2D)
        truth = (gt.view, gt.frame, gt.person_id, np.where(np.asarray(gt.visible)[..., None], gt.joints, np.nan))
    t_view, t_frame, t_person, t_joints = truth
    index = {(str(v), int(f), int(p)): i for i, (v, f, p) in enumerate(zip(t_view, t_frame, t_person))}
    errors = []
    kept = np.flatnonzero(np.asarray(poses2d.kept, bool))
    for r in kept:
        j = index.get((str(poses2d.view[r]), int(poses2d.frame[r]), int(poses2d.person[r])))
        if j is None:
            continue
        use = np.asarray(poses2d.confident[r], bool)
        d = np.linalg.norm(np.asarray(poses2d.keypoints[r][:, :2], float) - np.asarray(t_joints[j], float), axis=1)
        errors.append(d[use & np.isfinite(d)])
    err = np.concatenate(errors) if errors else np.zeros(0)
    nan = float("nan")
    return {"keypoint2d_error_px_mean": float(err.mean()) if err.size else nan,
            "keypoint2d_error_px_median": float(np.median(err)) if err.size else nan,
            "keypoint2d_pairs": float(err.size)}
