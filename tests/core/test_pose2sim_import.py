"""``eh_core.capture.pose2sim``: the Pose2Sim demo's Qualisys calibration read as Pose2Sim's
converter reads it, pinned against the file's own numbers (camera centres in millimetres, the
sub-pixel intrinsics), and the exo-only capture the importer writes (atomic, every bad input one
CaptureFormatError naming the file)."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from eh_core.calibration.known import known_camera_poses
from eh_core.capture import CaptureFormatError, read_colmap_text, read_exo_intrinsics, read_manifest
from eh_core.capture.pose2sim import import_pose2sim, read_qca


@pytest.fixture(scope="module")
def demo(realdata) -> Path:
    path = realdata / "pose2sim" / "Demo_SinglePerson"
    if not path.is_dir():
        pytest.skip(f"{path} not present")
    return path


def _qca(demo: Path) -> Path:
    return demo / "calibration" / "Calib.qca.txt"


def _raw(demo: Path) -> dict:
    """serial -> the XML attributes, read independently of the module under test."""
    out = {}
    for cam in ET.parse(_qca(demo)).getroot().iter("camera"):
        out[cam.get("serial")] = {"transform": {k: float(v) for k, v in cam.find("transform").attrib.items()},
                                  "intrinsic": {k: float(v) for k, v in cam.find("intrinsic").attrib.items()}}
    return out


def test_camera_centres_and_distances_are_the_file_positions_in_metres(demo):
    cams, raw = read_qca(_qca(demo)), _raw(demo)
    assert [c.name for c in cams] == ["cam01", "cam02", "cam03", "cam04"]
    for c in cams:
        t = raw[c.name]["transform"]
        np.testing.assert_allclose(c.centre, np.array([t["x"], t["y"], t["z"]]) / 1000, atol=1e-9)
    # pairwise centre distances: metres, and an actual room (cam01-cam03 6.1 m across)
    d13 = np.linalg.norm(cams[0].centre - cams[2].centre)
    assert 5.5 < d13 < 6.5
    # the cameras hang 1.7-2.1 m above the Qualisys floor (z = 0), looking down and inwards
    for c in cams:
        assert 1.5 < c.centre[2] < 2.3
        axis = c.T_cam_world[2, :3]  # optical axis in the world
        to_middle = np.array([0.0, 0.0, 1.0]) - c.centre
        assert axis[2] < 0 and axis @ to_middle / np.linalg.norm(to_middle) > 0.95
        assert c.T_cam_world[1, 2] < -0.8  # image "down" (OpenCV y) is world down: upright video


def test_intrinsics_are_the_sub_pixel_values_over_64(demo):
    cams, raw = read_qca(_qca(demo)), _raw(demo)
    for c in cams:
        i = raw[c.name]["intrinsic"]
        np.testing.assert_allclose([c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]],
                                   np.array([i["focalLengthU"], i["focalLengthV"], i["centerPointU"],
                                             i["centerPointV"]]) / 64, rtol=1e-12)
        np.testing.assert_allclose(c.dist, np.array([i["radialDistortion1"], i["radialDistortion2"],
                                                     i["tangentalDistortion1"], i["tangentalDistortion2"]]) / 64)
        assert (c.width, c.height) == (1088, 1920)
        # the principal point lies near the image centre (no flip by the height in Pose2Sim 0.10.49)
        assert abs(c.K[0, 2] - 544) < 40 and abs(c.K[1, 2] - 960) < 40


def test_projection_matches_opencv_with_pose2sim_conventions(demo):
    """A world point projects where OpenCV's projectPoints puts it with Pose2Sim's R, t, K, D."""
    import cv2

    for c in read_qca(_qca(demo)):
        X = np.array([[-1.3, 0.0, 1.0], [0.5, 0.5, 0.2]])
        R, t = c.T_cam_world[:3, :3], c.T_cam_world[:3, 3]
        expected, _ = cv2.projectPoints(X, cv2.Rodrigues(R)[0], t, c.K, c.dist)
        cam = R @ X.T + t[:, None]
        assert np.all(cam[2] > 0)  # in front of every camera
        uv = c.K[:2, :2] @ (cam[:2] / cam[2]) + c.K[:2, 2:3]
        assert np.abs(uv.T - expected.reshape(-1, 2)).max() < 2.0  # distortion (k / 64) moves < 2 px


def test_import_writes_an_exo_only_capture_with_known_calibration(demo, tmp_path):
    report = import_pose2sim(demo, tmp_path / "clip", max_frames=3)
    assert report.frames == 3 and report.fps == 60 and report.cameras == ["cam01", "cam02", "cam03", "cam04"]
    manifest = read_manifest(tmp_path / "clip")
    assert manifest.exo_cameras == report.cameras and manifest.frames == [1, 2, 3] and manifest.wearers == {}
    assert manifest.has_colmap and manifest.fps == 60
    assert list(manifest.width) == [1080, 1080, 1088, 1088] and set(manifest.height) == {1920}
    poses = known_camera_poses(manifest)
    assert poses.source == "known_calibration" and poses.devices == {}
    for c in read_qca(_qca(demo)):
        np.testing.assert_allclose(poses.pose(c.name)[:3, 3], c.centre, atol=1e-9)
        lens = poses.camera_model(c.name)  # project pixel convention again after COLMAP's +0.5
        np.testing.assert_allclose(lens.project(np.array([[0.0, 0.0, 1.0]]))[0], c.K[:2, 2], atol=1e-9)
    intr = read_exo_intrinsics(tmp_path / "clip" / "exo" / "cam03" / "intrinsics.json")
    assert intr.model == "OPENCV" and intr.params[2] == pytest.approx(read_qca(_qca(demo))[2].K[0, 2] + 0.5)
    assert len(read_colmap_text(tmp_path / "clip" / "colmap" / "workplace").points3D) == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left
    with pytest.raises(FileExistsError):
        import_pose2sim(demo, tmp_path / "clip", max_frames=1)


def _broken_demo(demo: Path, tmp_path: Path, old: str, new: str) -> Path:
    copy = tmp_path / "demo"
    (copy / "calibration").mkdir(parents=True)
    (copy / "videos").symlink_to(demo / "videos")
    text = _qca(demo).read_text()
    assert old in text
    (copy / "calibration" / "Calib.qca.txt").write_text(text.replace(old, new, 1))
    return copy


@pytest.mark.parametrize("old, new, problem", [
    ('focalLengthU="107599.671875"', 'focalLengthU="abc"', "focalLengthU='abc' is not a number"),
    ('r11="0.5536380477336265"', 'r11="0.9"', "is not a rotation"),
    ('<intrinsic ', '<intrinsicX ', "has no <intrinsic> element"),
    ('</cameras>', '</camera>', "invalid XML"),
])
def test_a_bad_calibration_is_one_error_naming_the_file_and_nothing_is_written(demo, tmp_path, old, new, problem):
    broken = _broken_demo(demo, tmp_path, old, new)
    with pytest.raises(CaptureFormatError, match=problem) as err:
        import_pose2sim(broken, tmp_path / "out")
    assert err.value.path == broken / "calibration" / "Calib.qca.txt"
    assert not (tmp_path / "out").exists()


def test_a_camera_without_its_video_is_named(demo, tmp_path):
    copy = tmp_path / "demo"
    shutil.copytree(demo / "calibration", copy / "calibration")
    (copy / "videos").mkdir()
    for name in ("cam01", "cam02", "cam04"):
        (copy / "videos" / f"{name}.mp4").symlink_to(demo / "videos" / f"{name}.mp4")
    with pytest.raises(CaptureFormatError, match="no video for calibrated camera.*cam03"):
        import_pose2sim(copy, tmp_path / "out")
    assert not list(tmp_path.glob(".out*")) and not (tmp_path / "out").exists()



def test_an_exo_only_capture_without_calibration_is_refused_naming_the_folder(demo, tmp_path):
    from eh_core.calibration.settings import CameraPosesError
    from eh_core.calibration.solve import solve_camera_poses_with_report

    import_pose2sim(demo, tmp_path / "clip", max_frames=1)
    poses, report = solve_camera_poses_with_report(tmp_path / "clip")
    assert poses.source == "known_calibration" and report.registered_exo == poses.views()
    shutil.rmtree(tmp_path / "clip" / "colmap")
    with pytest.raises(CameraPosesError, match="no Aria device .* no known exo calibration"):
        solve_camera_poses_with_report(tmp_path / "clip")
