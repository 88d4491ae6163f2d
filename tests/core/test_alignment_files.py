"""The release's alignment files (colmap/workplace/{colmap_from_aria,aria_from_colmap}_transforms.pkl):
reading them safely, using them in the camera-pose solve, and the agreement figures."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report
from eh_core.capture import CaptureFormatError
from eh_core.capture.alignment_files import (
    ARIA_FROM_COLMAP,
    COLMAP_FROM_ARIA,
    read_alignment_files,
    write_alignment_files,
)
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.evaluation.camera_poses import evaluate_camera_poses

from synthetic_clips import S_RANDOM, synthetic_clip_dir, workplace_from_gt


def _similarity(seed: int, scale: float = 2.5) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = scale * q * np.sign(np.linalg.det(q))
    m[:3, 3] = [1.0, -2.0, seed]
    return m


def test_round_trip_and_the_official_layout(tmp_path):
    forward = {"aria01": _similarity(1), "aria02": _similarity(2, 0.4)}
    write_alignment_files(tmp_path, forward)
    back = read_alignment_files(tmp_path)
    assert set(back) == {"aria01", "aria02"}
    np.testing.assert_array_equal(back["aria02"], forward["aria02"])
    # plain dicts of float64 4x4 arrays, the second the inverse of the first (official EgoExoScene)
    with open(tmp_path / ARIA_FROM_COLMAP, "rb") as f:
        inverse = pickle.load(f)
    np.testing.assert_allclose(inverse["aria01"] @ forward["aria01"], np.eye(4), atol=1e-12)
    assert read_alignment_files(tmp_path / "absent") is None


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


@pytest.mark.parametrize(("mutate", "problem"), [
    (lambda d: d.pop("aria02"), "differ from"),
    (lambda d: d.update(aria01=np.eye(4) * 2), "not the inverse|not a similarity"),
    (lambda d: d.update(aria01=np.eye(3)), "expected a finite 4x4"),
    (lambda d: d.update(camera=np.eye(4)), "is not a device name"),
    (lambda d: d.update(aria01=_Evil()), "refusing to load"),
])
def test_bad_files_name_the_file(tmp_path, mutate, problem):
    write_alignment_files(tmp_path, {"aria01": _similarity(1), "aria02": _similarity(2)})
    with open(tmp_path / ARIA_FROM_COLMAP, "rb") as f:
        data = pickle.load(f)
    mutate(data)
    (tmp_path / ARIA_FROM_COLMAP).write_bytes(pickle.dumps(data))
    with pytest.raises(CaptureFormatError, match=problem) as info:
        read_alignment_files(tmp_path)
    assert info.value.path in (tmp_path / ARIA_FROM_COLMAP, tmp_path / COLMAP_FROM_ARIA)


def test_only_one_file_is_an_error(tmp_path):
    write_alignment_files(tmp_path, {"aria01": _similarity(1)})
    (tmp_path / ARIA_FROM_COLMAP).unlink()
    with pytest.raises(CaptureFormatError, match="missing") as info:
        read_alignment_files(tmp_path)
    assert info.value.path == tmp_path / ARIA_FROM_COLMAP


def _true_files(clip) -> dict:
    """colmap_from_aria of the made-up model: S_RANDOM (world -> model) after each device's true
    VIO -> world transform (gt/devices.parquet)."""
    gt = read_ground_truth(clip)
    return {str(d): S_RANDOM.matrix @ T for d, T in zip(gt.devices.device, gt.devices.T_world_vio)}


def test_solve_uses_the_files_and_reports_the_agreement(tmp_path):
    clip = synthetic_clip_dir()
    workplace = workplace_from_gt(clip, tmp_path / "workplace", S_RANDOM)
    files = _true_files(clip)
    write_alignment_files(workplace, files)
    config = CameraPosesSettings(colmap_workplace_dir=str(workplace))
    poses, report = solve_camera_poses_with_report(clip, config)
    assert report.alignment_files["used"] and report.alignment_files["anchor"] == "aria01"
    figures = report.alignment_files["devices"]
    assert set(figures) == set(files)
    # Exact model and exact files: only the simulated VIO drift separates our fit from them (mm).
    for d, f in figures.items():
        assert f["position_error_m_max"] < 0.03 and f["rotation_error_deg"] < 0.5, (d, f)
        assert abs(f["scale_ratio"] - 1.0) < 0.01
    scores = evaluate_camera_poses(poses, clip)
    assert scores["ego_position_error_m_max"] <= 0.03
    # A file that moves aria01's world by 0.4 m: the figures see it, and the solve follows the file.
    shift = np.eye(4)
    shift[:3, 3] = [0.4, 0.0, 0.0]
    write_alignment_files(workplace, {**files, "aria01": files["aria01"] @ shift})
    moved, report = solve_camera_poses_with_report(clip, config)
    off = report.alignment_files["devices"]["aria01"]
    assert 0.35 < off["position_error_m_median"] < 0.45
    assert report.alignment_files["devices"]["aria02"]["position_error_m_max"] < 0.03
    # aria01 against the exo cameras: its world moved by 0.4 m relative to the model
    frame = int(poses.frames_of("aria01/rgb")[0])
    def offset(p):
        return p.pose("aria01/rgb", frame)[:3, 3] - p.pose("cam01")[:3, 3]
    assert 0.3 < np.linalg.norm(offset(moved) - offset(poses)) < 0.5
