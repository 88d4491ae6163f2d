"""``eh synth --layout release``: the release's layout, read back by the release reader, and
the pixels turned the way the official code expects (upright images, sensor-lens calib)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.cameras.orientation import upright_params
from eh_core.capture import read_aria_calib, read_manifest
from eh_core.capture.alignment_files import read_alignment_files
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.capture.sequence_config import find_sequence_config, read_sequence_config
from eh_core.evaluation.camera_poses import evaluate_camera_poses
from eh_core.release_annotations import read_release_annotations
from eh_core.synth import synthesize

ARGS = dict(scene="tagging", seed=3, frames=6, people=2, exo=4, size="tiny")


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    root = tmp_path_factory.mktemp("layouts")
    return (synthesize(root / "001_tagging", layout="release", **ARGS), synthesize(root / "ours", **ARGS))


def test_the_release_files_are_there_and_ours_are_not(clips):
    release, _ = clips
    m = read_manifest(release)
    assert m.aria_orientation == "upright" and m.has_colmap and m.has_mps == []
    assert not list(release.glob("exo/*/intrinsics.json")) and not list(release.glob("ego/*/mps"))
    assert set(read_alignment_files(release / "colmap" / "workplace")) == {"aria01", "aria02"}
    config = read_sequence_config(find_sequence_config(release))
    assert config.sequence == "001_tagging" and config.anchor_ego_camera == "aria01"
    assert {p.name for p in (release / "processed_data").iterdir()} == {
        "bboxes", "poses2d", "poses3d", "refine_poses3d", "fit_poses3d", "smpl"}


def test_aria_images_are_stored_upright(clips):
    release, ours = clips
    for stream in ("rgb", "left"):
        a = cv2.imread(str(release / "ego" / "aria01" / "images" / stream / "00003.jpg"), cv2.IMREAD_GRAYSCALE)
        b = cv2.imread(str(ours / "ego" / "aria01" / "images" / stream / "00003.jpg"), cv2.IMREAD_GRAYSCALE)
        assert a.shape == b.shape[::-1]
        # the sensor image turned 90 degrees clockwise (JPEG noise only; any other turn is ~40 off)
        assert np.abs(a.astype(float) - cv2.rotate(b, cv2.ROTATE_90_CLOCKWISE)).mean() < 4.0
        assert np.abs(a.astype(float) - cv2.rotate(b, cv2.ROTATE_90_COUNTERCLOCKWISE)).mean() > 8.0
    # the calib files keep the sensor lens; gt/ describes the stored images with the turned one
    calib = read_aria_calib(release / "ego" / "aria01" / "calib" / "00001.txt")
    gt = read_ground_truth(release)
    lens = gt.cameras.camera_model("aria01/left")
    np.testing.assert_allclose(lens.params, upright_params(calib.left.intrinsics, lens.width), atol=1e-9)


def test_ground_truth_2d_matches_the_upright_cameras(clips):
    release, _ = clips
    gt = read_ground_truth(release)
    j2 = gt.joints2d
    rows = np.flatnonzero((j2.view == "aria02/rgb") & j2.in_image.any(axis=1))
    assert rows.size
    r = rows[0]
    cam = camera_poses_from_ground_truth(release).posed_camera("aria02/rgb", int(j2.frame[r]))
    joints = gt.joints3d.joints[(gt.joints3d.person_id == j2.person_id[r]) & (gt.joints3d.frame == j2.frame[r])][0]
    seen = j2.in_image[r]
    np.testing.assert_allclose(cam.world_to_pixel(joints)[seen], j2.joints[r][seen], atol=1e-6)


def test_processed_data_reads_back_as_the_truth(clips):
    release, _ = clips
    gt = read_ground_truth(release)
    ann = read_release_annotations(release, read_manifest(release))
    rows = ann.rows_of("bboxes")
    visible = np.isfinite(gt.boxes2d.box_visible).all(axis=1)
    assert rows.size == int(visible.sum())
    order = np.lexsort((ann.person[rows], ann.frame[rows], ann.view[rows]))
    gt_rows = np.flatnonzero(visible)
    gt_order = np.lexsort((gt.boxes2d.person_id[gt_rows], gt.boxes2d.frame[gt_rows], gt.boxes2d.view[gt_rows]))
    np.testing.assert_allclose(ann.box[rows][order], gt.boxes2d.box_visible[gt_rows][gt_order], atol=1e-4)
    # 3D in the anchor's Aria world: back in the true world with its true VIO -> world transform
    T = gt.devices.T_world_vio[list(gt.devices.device).index("aria01")]
    r3 = ann.rows_of("refine_poses3d")
    first = r3[(ann.frame[r3] == 1) & (ann.person[r3] == 0)][0]
    world = ann.points[first, :, :3] @ T[:3, :3].T + T[:3, 3]
    truth = gt.joints3d.joints[(gt.joints3d.person_id == 0) & (gt.joints3d.frame == 1)][0]
    np.testing.assert_allclose(world, truth, atol=1e-9)


def test_camera_poses_of_the_release_clip(clips):
    """The solver on the release layout: the COLMAP model, the alignment files and the upright
    calib cameras. A wrong turn of the ego cameras would show as a ~90 degree ego error."""
    release, _ = clips
    poses, report = solve_camera_poses_with_report(release, CameraPosesSettings())
    assert poses.source == "colmap_workplace" and report.alignment_files["used"]
    scores = evaluate_camera_poses(poses, release)
    assert scores["ego_rotation_error_deg_max"] < 0.5  # VIO drift of 6 frames only
    assert scores["ego_position_error_m_max"] < 0.03
    # 3 RGB frames per device in the model (6 frames, every other one): too few for our own
    # alignment (10 needed), so the files alone align, and the figures say why there are none
    assert report.alignment_files["devices"] == {}
    assert "only 3" in report.alignment_files["our_alignment_error"]
