"""The release's processed_data, read as published (official EgoExoScene layouts), in both Aria
image orientations, and refused loudly when malformed."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from capture_factory import write_capture

from eh_core.capture import CaptureFormatError, read_manifest
from eh_core.exports.processed import to_human_frame
from eh_core.release_annotations import read_release_annotations


def _save(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.array(obj, dtype=object) if isinstance(obj, list) else obj, allow_pickle=True)


def _official_files(root):
    """processed_data as the official code writes it (np.save of lists / dicts of arrays)."""
    p = root / "processed_data"
    kp = np.c_[np.arange(17) + 10.0, np.arange(17) + 20.0, np.r_[np.ones(16), 0.0]]
    _save(p / "bboxes" / "cam01" / "rgb" / "00001.npy",
          [{"bbox": np.array([1.0, 2, 30, 40, 1]), "human_name": "aria01", "human_id": 0, "color": [0, 0, 255]},
           {"bbox": np.array([5.0, 6, 7, 8, 1]), "human_name": "aria09", "human_id": 8, "color": [0, 0, 255]}])
    _save(p / "bboxes" / "aria02" / "rgb" / "00002.npy",
          [{"bbox": np.array([3.0, 4, 13, 24, 1]), "human_name": "aria01", "human_id": 0, "color": [0, 0, 255]}])
    _save(p / "poses2d" / "aria02" / "rgb" / "00002.npy",
          [{"bbox": np.array([3.0, 4, 13, 24, 1]), "human_name": "aria01", "keypoints": kp}])
    joints = np.c_[np.random.default_rng(0).normal(size=(17, 3)), np.ones(17)]
    joints[3, 3] = 0.0
    for kind in ("poses3d", "refine_poses3d", "fit_poses3d"):
        _save(p / kind / "00001.npy", {"aria01": joints, "aria02": joints * 2})
    _save(p / "smpl" / "00001.npy", {"aria01": {"joints": joints[:, :3], "vertices": np.zeros((6890, 3))},
                                     "aria02": {"joints": np.zeros((45, 3))}})  # not COCO-17: skipped
    return kp, joints


def test_release_capture_reads_every_kind_in_the_stored_frame(tmp_path):
    cap = write_capture(tmp_path / "001_tagging", aria_devices=2, write_metadata=False, with_mps=False,
                        with_colmap=False)
    kp, joints = _official_files(cap.root)
    manifest = read_manifest(cap.root)
    assert manifest.aria_orientation == "upright"
    ann = read_release_annotations(cap.root, manifest)
    assert ann.counts == {"bboxes": 2, "poses2d": 1, "poses3d": 2, "refine_poses3d": 2, "fit_poses3d": 2, "smpl": 1}
    assert ann.anchor == "aria01"
    rows = ann.rows_of("bboxes")
    assert ann.view[rows].tolist() == ["cam01", "aria02/rgb"]  # aria09 wears no glasses of this clip
    np.testing.assert_array_equal(ann.box[rows], [[1, 2, 30, 40], [3, 4, 13, 24]])  # upright: as stored
    r = ann.rows_of("poses2d")[0]
    np.testing.assert_array_equal(ann.points[r, :16, :2], kp[:16, :2])
    assert np.isnan(ann.points[r, 16, :2]).all()  # score 0: no keypoint
    r3 = ann.rows_of("refine_poses3d")
    assert ann.person[r3].tolist() == [0, 1]
    np.testing.assert_allclose(ann.points[r3[1], 5, :3], 2 * joints[5, :3])
    assert np.isnan(ann.points[r3[0], 3, :3]).all()  # valid 0
    assert ann.person[ann.rows_of("smpl")].tolist() == [0]


def test_sensor_capture_turns_ego_2d_back(tmp_path):
    cap = write_capture(tmp_path / "clip", aria_devices=2, with_mps=False, with_colmap=False, rgb_size=(48, 48))
    kp, _ = _official_files(cap.root)
    manifest = read_manifest(cap.root)
    assert manifest.aria_orientation == "sensor"
    ann = read_release_annotations(cap.root, manifest)
    r = ann.rows_of("poses2d")[0]
    # what the exporter would have written from these pixels is what the file holds
    np.testing.assert_allclose(to_human_frame(ann.points[r, :16, :2], 48), kp[:16, :2])
    assert read_release_annotations(write_capture(tmp_path / "bare", with_colmap=False, with_mps=False).root,
                                    manifest) is None


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.parametrize(("content", "problem"), [
    ({"aria01": np.zeros((17, 4))}, "expected a saved list"),
    ([{"bbox": np.zeros(5)}], "'bbox' and 'human_name'"),
    ([{"bbox": "abc", "human_name": "aria01"}], "bbox is not numeric"),
    ([{"bbox": np.zeros(5), "human_name": 3}], "human_name must be a device name"),
    ([_Evil()], "refusing to load posix.system|refusing to load os.system|refusing to load nt.system"),
])
def test_malformed_files_are_named(tmp_path, content, problem):
    cap = write_capture(tmp_path / "001_tagging", write_metadata=False, with_mps=False, with_colmap=False)
    path = cap.root / "processed_data" / "bboxes" / "cam01" / "rgb" / "00001.npy"
    _save(path, content)
    with pytest.raises(CaptureFormatError, match=problem) as info:
        read_release_annotations(cap.root, read_manifest(cap.root))
    assert info.value.path == path
    assert json.dumps(str(info.value))  # one readable message


def test_release_evaluation_covers_every_evaluator():
    from eh_core.evaluation import evaluators
    from eh_core.evaluation.release import PRODUCT_ORDER

    assert tuple(evaluators()) == PRODUCT_ORDER


def test_against_release_reproduces_the_gt_figures_on_the_release_sample_clip():
    """tagging_s01 (release layout): its processed_data is made from its gt/, so our products
    score the same against both (2D exactly; 3D through different world maps: the rig alignment
    to gt, the anchor's VIO transform to the release)."""
    from annotation_products import CLIP, sample_products

    from eh_core.evaluation import evaluate_products
    from eh_core.evaluation.release import evaluate_against_release

    products = sample_products(CLIP)
    products.pop("clip_manifest")
    gt = evaluate_products(CLIP, products)
    release = evaluate_against_release(products, read_release_annotations(CLIP, read_manifest(CLIP)))
    assert set(release) == set(gt)
    for key in ("box_iou_mean", "box_id_accuracy", "box_recall", "box_precision", "keypoint2d_error_px_mean"):
        assert release[key] == pytest.approx(gt[key], rel=1e-9), key
    assert abs(release["mpjpe_refined_m"] - gt["mpjpe_refined_m"]) < 1e-3
    assert np.isnan(release["camera_rotation_error_deg_median"])  # not in processed_data


def test_wholebody_keypoints_are_cut_to_the_coco_body(tmp_path):
    """The official 2D model is COCO-WholeBody (133 keypoints; the first 17 are COCO-17)."""
    cap = write_capture(tmp_path / "001_tagging", write_metadata=False, with_mps=False, with_colmap=False)
    kp = np.c_[np.arange(133) + 1.0, np.arange(133) + 2.0, np.ones(133)]
    _save(cap.root / "processed_data" / "poses2d" / "cam01" / "rgb" / "00001.npy",
          [{"bbox": np.array([0.0, 0, 9, 9, 1]), "human_name": "aria01", "keypoints": kp}])
    ann = read_release_annotations(cap.root, read_manifest(cap.root))
    np.testing.assert_array_equal(ann.points[ann.rows_of("poses2d")[0], :, :2], kp[:17, :2])
