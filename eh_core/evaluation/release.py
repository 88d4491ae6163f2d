"""Products of a clip against the release's own annotations (``eh eval annotation CLIP
--against release``): the same evaluators and keys as against ``gt/``, with the references
taken from ``processed_data`` (``eh_core.release_annotations.ReleaseAnnotations``):

| our product | reference | keys |
| --- | --- | --- |
| boxes_2d | ``bboxes`` | box_iou_mean, box_id_accuracy, box_recall, ... |
| poses_2d | ``poses2d`` (keypoints with score > 0) | keypoint2d_error_px_mean, ... |
| poses_3d | ``poses3d`` (valid joints) | mpjpe_m, mpjpe_median_m, poses3d_valid_fraction |
| poses_3d_refined | ``refine_poses3d`` | mpjpe_refined_m, mpjpe_refined_all_m |
| meshes | ``smpl`` COCO-17 ``joints`` (else ``fit_poses3d``) | mesh_mpjpe_m (pve / chamfer: NaN, no reference mesh) |
| camera_poses | — (not in processed_data) | the camera keys, NaN |

3D references are in the anchor device's Aria world; ours are mapped there by the inverse of
``camera_poses.devices[anchor]["T_world_vio"]`` (that device's VIO world -> our world).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from eh_core.calibration.alignment import Similarity
from eh_core.release_annotations import ReleaseAnnotations

# eh_core.evaluation.evaluators()' order (not imported: the package imports this module)
PRODUCT_ORDER = ("camera_poses", "boxes_2d", "poses_2d", "poses_3d", "poses_3d_refined", "meshes")
_NO_DIR = Path("/nonexistent-gt")  # the evaluators read no gt/ file when given a reference


def _truth_2d(ann: ReleaseAnnotations, kind: str) -> tuple:
    rows = ann.rows_of(kind)
    return ann.view[rows], ann.frame[rows], ann.person[rows], ann.box[rows], ann.points[rows]


def _truth_3d(ann: ReleaseAnnotations, kind: str) -> tuple:
    rows = ann.rows_of(kind)
    return ann.person[rows], ann.frame[rows], ann.points[rows][..., :3]


def world_to_release(camera_poses, anchor: str) -> Similarity | None:
    """Our world -> the anchor device's Aria world (None without camera poses: compared as is)."""
    if camera_poses is None:
        return None
    info = camera_poses.devices.get(anchor)
    if info is None:
        raise KeyError(f"camera_poses has no device {anchor!r} (the release's anchor); devices {sorted(camera_poses.devices)}")
    return Similarity.from_matrix(np.asarray(info["T_world_vio"], dtype=np.float64)).inverse()


def evaluate_against_release(products: Mapping[str, Any], annotations: ReleaseAnnotations) -> dict[str, float]:
    """Every product in ``products`` (asset key -> product) against ``annotations``; one flat
    dict with the keys ``evaluate_products`` gives against gt/ (module docstring)."""
    from eh_core.evaluation.boxes import evaluate_boxes
    from eh_core.evaluation.camera_poses import KEYS as CAMERA_KEYS
    from eh_core.evaluation.keypoints2d import evaluate_poses_2d
    from eh_core.evaluation.meshes import evaluate_meshes
    from eh_core.evaluation.poses import evaluate_poses_3d, evaluate_poses_3d_refined

    to_release = world_to_release(products.get("camera_poses"), annotations.anchor)
    result: dict[str, float] = {}
    for key in PRODUCT_ORDER:
        if key not in products:
            continue
        product = products[key]
        if key == "camera_poses":
            result.update(dict.fromkeys(CAMERA_KEYS, float("nan")))
        elif key == "boxes_2d":
            view, frame, person, box, _ = _truth_2d(annotations, "bboxes")
            result.update(evaluate_boxes(product, _NO_DIR, truth=(view, frame, person, box)))
        elif key == "poses_2d":
            view, frame, person, _, points = _truth_2d(annotations, "poses2d")
            result.update(evaluate_poses_2d(product, _NO_DIR, truth=(view, frame, person, points[..., :2])))
        elif key == "poses_3d":
            result.update(evaluate_poses_3d(product, _NO_DIR, to_release, truth=_truth_3d(annotations, "poses3d")))
        elif key == "poses_3d_refined":
            result.update(evaluate_poses_3d_refined(product, _NO_DIR, to_release,
                                                    truth=_truth_3d(annotations, "refine_poses3d")))
        elif key == "meshes":
            kind = "smpl" if annotations.rows_of("smpl").size else "fit_poses3d"
            result.update(evaluate_meshes(product, _NO_DIR, to_release, truth=_truth_3d(annotations, kind)))
    return result
