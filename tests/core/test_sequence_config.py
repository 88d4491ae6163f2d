"""Per-sequence settings (the official ``egohumans/configs/**.yaml``), exclusions in the manifest,
manual exo cameras / intrinsics and the official rule for Aria images in a COLMAP model."""

from __future__ import annotations

import numpy as np
import pytest
from capture_factory import write_capture

from eh_core.calibration.reconstruction import read_workplace
from eh_core.capture import (
    CaptureFormatError,
    ColmapCamera,
    ColmapImage,
    ColmapModel,
    read_colmap_text,
    read_manifest,
    write_colmap_text,
)
from eh_core.capture.colmap_images import classify_images
from eh_core.capture.sequence_config import SequenceConfig, read_sequence_config

# The shape of an official per-sequence file (egohumans/configs/fencing/001_fencing.yaml): the
# keys read here, plus some of the official pipeline's own keys, which are ignored.
OFFICIAL_STYLE = """SEQUENCE: '003_tagging'
INVALID_ARIAS: ['aria02']
INVALID_EXOS: ['cam02']

CALIBRATION:
  MANUAL_EXO_CAMERAS: {manual}
  MANUAL_INTRINSICS_OF_EXO_CAMERAS: {of}
  MANUAL_INTRINSICS_FROM_EXO_CAMERAS: {src}
  ANCHOR_EGO_CAMERA: 'aria03'

BBOX:
  MIN_VERTICES: 40
  EGO:
    MIN_AREA_RATIO: 0.001
POSE3D:
  MIN_VIEWS: 2
"""


def _write_config(folder, manual="[]", of="[]", src="[]", name="003_tagging.yaml"):
    path = folder / name
    path.write_text(OFFICIAL_STYLE.format(manual=manual, of=of, src=src))
    return path


def test_official_style_file_is_read(tmp_path):
    config = read_sequence_config(_write_config(tmp_path, manual="['cam03']", of="['cam04']", src="['cam01']"))
    assert config.invalid_arias == ("aria02",) and config.invalid_exos == ("cam02",)
    assert config.manual_exo_cameras == ("cam03",) and config.manual_intrinsics == {"cam04": "cam01"}
    assert config.anchor_ego_camera == "aria03" and config.sequence == "003_tagging"
    assert SequenceConfig.from_dict(config.to_dict()) == config
    defaults = tmp_path / "empty.yaml"
    defaults.write_text("SEQUENCE: '001_tagging'\n")
    assert read_sequence_config(defaults).anchor_ego_camera == "aria01"  # official default.py


@pytest.mark.parametrize(("text", "problem"), [
    ("INVALID_ARIAS: aria02\n", "INVALID_ARIAS must be a list"),
    ("INVALID_EXOS: ['camera2']\n", "'camera2' is not a camera name"),
    ("CALIBRATION:\n  MANUAL_INTRINSICS_OF_EXO_CAMERAS: ['cam01']\n", "they pair up one to one"),
    ("CALIBRATION:\n  ANCHOR_EGO_CAMERA: 3\n", "ANCHOR_EGO_CAMERA must be a device name"),
    ("INVALID_ARIAS: [\n", "invalid YAML"),
    ("- a\n- b\n", "must hold a YAML mapping"),
])
def test_malformed_files_name_the_file_and_the_problem(tmp_path, text, problem):
    path = tmp_path / "seq.yaml"
    path.write_text(text)
    with pytest.raises(CaptureFormatError, match=problem) as info:
        read_sequence_config(path)
    assert info.value.path == path


def test_excluded_devices_and_cameras_leave_the_manifest(tmp_path):
    cap = write_capture(tmp_path / "003_tagging", exo_cameras=3, aria_devices=3, write_metadata=False,
                        with_mps=False, with_colmap=False)
    _write_config(cap.root)
    # an excluded device or camera is never read: a broken one does not matter
    for f in (cap.root / "ego" / "aria02" / "calib").glob("*.txt"):
        f.unlink()
    (cap.root / "exo" / "cam02" / "images" / "00002.jpg").unlink()
    m = read_manifest(cap.root)
    assert m.exo_cameras == ["cam01", "cam03"] and m.ego_devices == ["aria01", "aria03"]
    assert not any(str(v).startswith(("aria02", "cam02")) for v in m.view)
    assert m.wearers == {"aria01": 0, "aria03": 1}  # official: order among the valid Arias
    assert m.sequence_config["anchor_ego_camera"] == "aria03"
    # an explicit file wins over the folder's; without exclusions the broken device is read
    explicit = tmp_path / "none.yaml"
    explicit.write_text("SEQUENCE: '003_tagging'\n")
    with pytest.raises(CaptureFormatError, match="no calibration|calibration folder|no calibration files"):
        read_manifest(cap.root, sequence_config=explicit)


def test_bad_settings_against_the_capture(tmp_path):
    cap = write_capture(tmp_path / "003_tagging", exo_cameras=3, aria_devices=3, write_metadata=False,
                        with_mps=False, with_colmap=False)
    _write_config(cap.root, manual="['cam03']")
    with pytest.raises(CaptureFormatError, match="missing: cam03 is in CALIBRATION.MANUAL_EXO_CAMERAS") as info:
        read_manifest(cap.root)
    assert info.value.path == cap.root / "colmap" / "workplace" / "cam03.npy"
    path = _write_config(cap.root, manual="['cam02']")  # an excluded camera cannot be manual
    with pytest.raises(CaptureFormatError, match="'cam02' is not a valid camera") as info:
        read_manifest(cap.root)
    assert info.value.path == path
    path.write_text("INVALID_ARIAS: ['aria01']\n")  # the default anchor, excluded
    with pytest.raises(CaptureFormatError, match="ANCHOR_EGO_CAMERA 'aria01' is not a valid device"):
        read_manifest(cap.root)
    (cap.root / "second.yml").write_text("SEQUENCE: 'x'\n")
    with pytest.raises(CaptureFormatError, match="two sequence configs: 003_tagging.yaml and second.yml"):
        read_manifest(cap.root)


def _pose(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = [seed, 1.0, 2.0]
    return T


def _release_like_model(folder):
    cameras = {1: ColmapCamera(1, "OPENCV_FISHEYE", 3840, 2160, np.array([1800.0, 1800, 1920, 1080, 0.1, 0, 0, 0])),
               2: ColmapCamera(2, "OPENCV_FISHEYE", 1408, 1408, np.array([600.0, 600, 704, 704, 0.3, 0, 0, 0])),
               3: ColmapCamera(3, "PINHOLE", 256, 256, np.array([200.0, 200, 128, 128]))}
    images = {1: ColmapImage.from_pose(1, _pose(1), 1, "cam01/00001.jpg"),
              2: ColmapImage.from_pose(2, _pose(2), 2, "aria01/00007.jpg"),  # 1408x1408: Aria
              3: ColmapImage.from_pose(3, _pose(3), 2, "rotated/00008.jpg"),  # Aria, but which device?
              4: ColmapImage.from_pose(4, _pose(4), 3, "aria02/rgb/00009.jpg"),  # by its name prefix
              5: ColmapImage.from_pose(5, _pose(5), 1, "cam03/00001.jpg")}
    write_colmap_text(ColmapModel(cameras, images, {}), folder)
    return folder


def test_aria_images_of_a_colmap_model_follow_the_official_rule(tmp_path):
    model = read_colmap_text(_release_like_model(tmp_path / "workplace"))
    roles = classify_images(model)
    assert [(r.kind, r.group, r.frame, r.name) for _, r in sorted(roles.items())] == [
        ("exo", "cam01", 1, "cam01/00001.jpg"),
        ("ego", "aria01", 7, "aria01/rgb/00007.jpg"),
        ("unknown", "", 8, "rotated/00008.jpg"),
        ("ego", "aria02", 9, "aria02/rgb/00009.jpg"),
        ("exo", "cam03", 1, "cam03/00001.jpg"),
    ]


def test_manual_exo_camera_pose_and_borrowed_intrinsics(tmp_path):
    folder = _release_like_model(tmp_path / "workplace")
    manual = _pose(9)
    np.save(folder / "cam02.npy", manual[:3])  # the official file keeps [:3, :]
    settings = {"manual_exo_cameras": ["cam02", "cam03"], "manual_intrinsics": {"cam02": "cam01"}}
    np.save(folder / "cam03.npy", manual)
    recon = read_workplace(folder, {"cam01/00001.jpg": None, "cam02/00001.jpg": None}, settings)
    np.testing.assert_allclose(recon.T_cam_world["cam02/00001.jpg"], manual)
    np.testing.assert_allclose(recon.T_cam_world["cam03/00001.jpg"], manual)  # replaces the model's pose
    assert recon.cameras["cam02"] == recon.cameras["cam01"]
    assert "aria01/rgb/00007.jpg" in recon.T_cam_world and "rotated/00008.jpg" not in recon.T_cam_world
    np.save(folder / "cam02.npy", np.zeros((3, 3)))
    with pytest.raises(CaptureFormatError, match=r"expected a finite \(4, 4\) or \(3, 4\)") as info:
        read_workplace(folder, {}, settings)
    assert info.value.path == folder / "cam02.npy"
    np.save(folder / "cam02.npy", manual)
    with pytest.raises(CaptureFormatError, match="no intrinsics for cam02"):
        read_workplace(folder, {}, {"manual_exo_cameras": ["cam02"]})
