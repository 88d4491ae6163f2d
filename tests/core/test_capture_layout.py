"""Capture layout: discovery, slugs, the ClipManifest, and every malformed-input case."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from capture_factory import write_capture

from eh_core.capture import (
    CaptureFormatError,
    ClipManifest,
    discover_captures,
    is_capture_dir,
    jpeg_size,
    read_manifest,
    slugify,
)


@pytest.fixture
def capture(tmp_path):
    return write_capture(tmp_path / "clip01", exo_cameras=2, aria_devices=2, frames=3)


def _error(fn, *args, **kwargs) -> CaptureFormatError:
    with pytest.raises(CaptureFormatError) as info:
        fn(*args, **kwargs)
    return info.value


# --------------------------------------------------------------------------- slugs, discovery
def test_slugify_keeps_allowed_characters_and_folds_the_rest():
    assert slugify("01_tagging/001_tagging") == "01_tagging-001_tagging"
    assert slugify("  Fencing Clip (2)  ") == "fencing-clip-2"
    assert slugify("Café-ä") == "cafe-a"  # accents folded, not dropped
    assert slugify("a--b") == "a--b"  # '-' is allowed, so runs of it stay
    with pytest.raises(ValueError):
        slugify("???")


def test_discover_finds_nested_release_layout_and_stops_at_captures(tmp_path):
    root = tmp_path / "data"
    write_capture(root / "01_tagging" / "001_tagging", with_mps=False, with_colmap=False)
    write_capture(root / "02_fencing" / "003_fencing", with_mps=False, with_colmap=False)
    # a capture-looking folder inside a capture is part of it, not a capture of its own
    (root / "01_tagging" / "001_tagging" / "processed_data" / "ego").mkdir(parents=True)
    (root / ".hidden" / "clip" / "exo").mkdir(parents=True)
    found = discover_captures(root)
    assert found == {
        "01_tagging-001_tagging": root / "01_tagging" / "001_tagging",
        "02_fencing-003_fencing": root / "02_fencing" / "003_fencing",
    }
    assert all(is_capture_dir(p) for p in found.values()) and not is_capture_dir(root)


def test_discover_keys_a_root_that_is_a_capture_by_its_name(capture):
    assert discover_captures(capture.root) == {"clip01": capture.root}


def test_discover_refuses_missing_and_empty_roots_and_slug_clashes(tmp_path):
    error = _error(discover_captures, tmp_path / "nope")
    assert error.path == tmp_path / "nope" and "not found" in error.problem
    (tmp_path / "empty" / "notes").mkdir(parents=True)
    error = _error(discover_captures, tmp_path / "empty")
    assert error.path == tmp_path / "empty" and "no capture folders" in error.problem
    for name in ("clip A", "clip-a"):
        (tmp_path / "clash" / name / "exo").mkdir(parents=True)
    error = _error(discover_captures, tmp_path / "clash")
    assert "'clip-a'" in error.problem and "clip A" in str(error) and "clip-a" in str(error)


# --------------------------------------------------------------------------- the manifest
def test_manifest_describes_every_view(capture):
    m = read_manifest(capture.root)
    assert list(m.view) == ["cam01", "cam02"] + [f"aria0{d}/{s}" for d in (1, 2) for s in ("rgb", "left", "right")]
    assert list(m.kind) == ["exo"] * 2 + ["ego"] * 6
    assert list(m.stream[:3]) == ["", "", "rgb"]
    assert list(m.width) == [64, 64, 48, 64, 64, 48, 64, 64] and list(m.height) == [48] * 8
    assert list(m.num_images) == [3] * 8
    assert m.image_dir[0] == "exo/cam01/images" and m.image_dir[3] == "ego/aria01/images/left"
    assert m.frames == [1, 2, 3]
    assert m.timestamps_s == pytest.approx([0.0, 0.05, 0.1], abs=1e-15)  # (f - 1) / 20, float rounding only
    assert (m.clip, m.scene, m.split, m.fps) == ("clip01", "tagging", "train", 20.0)
    assert m.wearers == {"aria01": 0, "aria02": 1}
    assert m.has_colmap and m.has_mps == ["aria01", "aria02"] and not m.has_gt
    assert m.simulated == ["images"] and m.root == str(capture.root.resolve())
    assert m.exo_cameras == ["cam01", "cam02"] and m.ego_devices == ["aria01", "aria02"]
    back = ClipManifest.from_table(m.to_table())
    np.testing.assert_array_equal(back.view, m.view)
    assert back.frames == m.frames and back.wearers == m.wearers


def test_manifest_defaults_without_metadata_follow_the_release(tmp_path):
    cap = write_capture(tmp_path / "01_tagging" / "004_tagging", aria_devices=2, write_metadata=False,
                        with_mps=False, with_colmap=False, first_frame=1, frames=2)
    m = read_manifest(cap.root, clip="01_tagging-004_tagging")
    assert (m.clip, m.scene, m.split, m.fps) == ("01_tagging-004_tagging", "tagging", "train", 20.0)
    assert m.wearers == {"aria01": 0, "aria02": 1}  # ariaNN is person NN - 1
    assert not m.has_colmap and m.has_mps == [] and m.simulated == []


def test_manifest_of_exo_only_and_gt_and_common_gaps(tmp_path):
    cap = write_capture(tmp_path / "exo_only", aria_devices=0, frames=4, with_colmap=False)
    (cap.root / "gt").mkdir()
    (cap.root / "gt" / "poses3d.parquet").write_bytes(b"x")
    for view in ("cam01", "cam02"):  # a gap that every view shares is allowed
        (cap.root / "exo" / view / "images" / "00003.jpg").unlink()
    m = read_manifest(cap.root)
    assert m.frames == [1, 2, 4] and m.timestamps_s == pytest.approx([0.0, 0.05, 0.15], abs=1e-15)
    assert m.has_gt and m.wearers == {} and list(m.kind) == ["exo", "exo"]


# --------------------------------------------------------------------------- malformed input
def test_missing_capture_folder_and_missing_stream_folder(capture, tmp_path):
    error = _error(read_manifest, tmp_path / "absent")
    assert error.path == tmp_path / "absent" and "not found" in error.problem
    shutil.rmtree(capture.root / "ego" / "aria02" / "images" / "right")
    error = _error(read_manifest, capture.root)
    assert error.path == capture.root / "ego" / "aria02" / "images" / "right" and "not found" in error.problem


def test_folder_without_ego_or_exo_is_not_a_capture(tmp_path):
    (tmp_path / "x" / "images").mkdir(parents=True)
    assert "neither ego/ nor exo/" in _error(read_manifest, tmp_path / "x").problem


def test_a_stream_with_no_images(capture):
    folder = capture.root / "ego" / "aria01" / "images" / "left"
    for image in folder.glob("*.jpg"):
        image.unlink()
    error = _error(read_manifest, capture.root)
    assert error.path == folder and "no images" in error.problem


def test_gap_in_one_view_only_names_the_view_and_frame(capture):
    (capture.root / "exo" / "cam02" / "images" / "00002.jpg").unlink()
    error = _error(read_manifest, capture.root)
    assert error.path == capture.root / "exo" / "cam02" / "images"
    assert "00002.jpg" in error.problem and "exo/cam01/images" in error.problem


def test_extra_images_are_ignored_with_a_warning(capture, caplog):
    """Frames come from the calib files (official ``AriaHuman.total_time``); an image for a frame
    they lack is left out and reported with its view and the count, never fatal."""
    images = capture.root / "ego" / "aria02" / "images" / "rgb"
    shutil.copy(images / "00003.jpg", images / "00004.jpg")
    shutil.copy(images / "00003.jpg", images / "00005.jpg")
    (images / "00005.jpg").write_bytes(b"broken")  # a bad extra image is not a bad frame either
    with caplog.at_level("WARNING", logger="eh_core.capture.layout"):
        m = read_manifest(capture.root, on_bad_image="fail")
    assert m.frames == [1, 2, 3] and m.extra_images == {"aria02/rgb": 2} and m.bad_images == {}
    assert "aria02/images/rgb: 2 image(s)" in caplog.text and "00004.jpg" in caplog.text


def test_exo_only_extra_frame_in_one_view_names_the_views_lacking_it(tmp_path):
    capture = write_capture(tmp_path / "exo_only", aria_devices=0, frames=3, with_colmap=False)
    images = capture.root / "exo" / "cam02" / "images"
    shutil.copy(images / "00003.jpg", images / "00004.jpg")
    error = _error(read_manifest, capture.root)
    assert error.path == capture.root / "exo" / "cam01" / "images" and "00004.jpg" in error.problem


def test_two_files_for_one_frame(capture):
    images = capture.root / "exo" / "cam01" / "images"
    shutil.copy(images / "00002.jpg", images / "0002.jpg")
    error = _error(read_manifest, capture.root)
    assert "duplicate frame 2" in error.problem and error.path.parent == images


def test_missing_and_extra_calibration_files(capture):
    calib = capture.root / "ego" / "aria01" / "calib"
    (calib / "00002.txt").rename(calib / "00009.txt")
    error = _error(read_manifest, capture.root)
    assert error.path == calib and "00002.txt" in error.problem and "aria02 has" in error.problem
    (calib / "00009.txt").rename(calib / "00002.txt")
    shutil.copy(calib / "00003.txt", calib / "00004.txt")  # a frame only aria01 has
    error = _error(read_manifest, capture.root)
    other = capture.root / "ego" / "aria02" / "calib"
    assert error.path == other and "00004.txt" in error.problem and "aria01 has" in error.problem
    shutil.copy(other / "00003.txt", other / "00004.txt")  # both have it; no view has its images
    error = _error(read_manifest, capture.root)
    assert error.path == capture.root / "exo" / "cam01" / "images"
    assert "00004.jpg" in error.problem and "no view has it" in error.problem


def test_malformed_calib_file_is_reported_by_the_manifest(capture):
    path = capture.root / "ego" / "aria02" / "calib" / "00003.txt"
    lines = path.read_text().splitlines()
    lines[4] = " ".join(lines[4].split()[:-1])  # line 5: left intrinsics with 14 values
    path.write_text("\n".join(lines) + "\n")
    error = _error(read_manifest, capture.root)
    assert (error.path, error.line) == (path, 5) and "found 14" in error.problem


def test_metadata_rules(capture):
    path = capture.root / "metadata.json"
    meta = json.loads(path.read_text())
    for change, expected in [
        ({"split": "val"}, "split"),
        ({"fps": 0}, "fps"),
        ({"format": "other"}, "format"),
        ({"version": 2}, "version"),
        ({"wearers": {"aria01": 0, "aria02": 0}}, "one person id to two devices"),
        ({"wearers": {"aria01": 0}}, "wearers names devices"),
        ({"simulated": "images"}, "simulated"),
    ]:
        path.write_text(json.dumps({**meta, **change}))
        error = _error(read_manifest, capture.root)
        assert error.path == path and expected in error.problem, change
    path.write_text('{\n  "split": "train",\n  "fps": 20,,\n}')
    error = _error(read_manifest, capture.root)
    assert error.path == path and error.line == 3  # the stray comma


def test_incomplete_colmap_model_and_bad_trajectory_header(capture):
    (capture.root / "colmap" / "workplace" / "points3D.txt").unlink()
    error = _error(read_manifest, capture.root)
    assert "points3D.txt missing" in error.problem
    shutil.rmtree(capture.root / "colmap")
    csv = capture.root / "ego" / "aria01" / "mps" / "closed_loop_trajectory.csv"
    csv.write_text("graph_uid,tracking_timestamp_us\n")
    error = _error(read_manifest, capture.root)
    assert (error.path, error.line) == (csv, 1) and "tx_world_device" in error.problem


def test_an_image_that_is_not_a_jpeg(capture):
    image = capture.root / "exo" / "cam01" / "images" / "00001.jpg"
    image.write_bytes(b"GIF89a not a frame image")
    error = _error(read_manifest, capture.root, on_bad_image="fail")
    assert error.path == image and "not a JPEG or PNG" in error.problem
    manifest = read_manifest(capture.root)  # the default drops the frame and names the file
    assert 1 not in manifest.frames and list(manifest.bad_images) == ["exo/cam01/images/00001.jpg"]


# --------------------------------------------------------------------------- JPEG header
@pytest.mark.parametrize("progressive", [False, True])
def test_jpeg_size_matches_the_decoded_image(tmp_path, progressive):
    rng = np.random.default_rng(1)
    for w, h in [(1, 1), (640, 360), (17, 1001)]:
        path = tmp_path / f"{w}x{h}.jpg"
        flags = [cv2.IMWRITE_JPEG_PROGRESSIVE, int(progressive)]
        cv2.imwrite(str(path), rng.integers(0, 255, (h, w, 3), dtype=np.uint8), flags)
        assert jpeg_size(path) == (w, h)


def test_jpeg_size_of_real_photos(realdata):
    photos = sorted((realdata / "coco_people").glob("*.jpg"))
    assert photos
    for photo in photos:  # real camera JPEGs, with their own headers
        h, w = cv2.imread(str(photo)).shape[:2]
        assert jpeg_size(photo) == (w, h)


def test_truncated_jpeg(tmp_path):
    path = tmp_path / "cut.jpg"
    cv2.imwrite(str(path), np.zeros((8, 8, 3), np.uint8))
    path.write_bytes(path.read_bytes()[:20])
    with pytest.raises(CaptureFormatError, match="truncated JPEG"):
        jpeg_size(Path(path))
