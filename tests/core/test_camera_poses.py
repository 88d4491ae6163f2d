"""camera_poses: the product, the gt oracle, the solver (from a COLMAP workplace and by SfM),
the evaluator and the loud failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eh_core.calibration.alignment import AlignmentError
from eh_core.calibration.ground_plane import GroundPlaneError
from eh_core.calibration.settings import CameraPosesError, CameraPosesSettings
from eh_core.calibration.sfm import SfmError
from eh_core.calibration.solve import solve_camera_poses, solve_camera_poses_with_report
from eh_core.camera_poses import CameraPoses, camera_poses_from_ground_truth, device_head_positions
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.evaluation.camera_poses import KEYS, camera_pose_errors, evaluate_camera_poses
from eh_core.products import ProductSchemaError

from synthetic_clips import S_RANDOM, mps_clip_dir, synthetic_clip_dir, workplace_from_gt


@pytest.fixture(scope="module")
def clip() -> Path:
    return synthetic_clip_dir()


@pytest.fixture(scope="module")
def oracle(clip) -> CameraPoses:
    return camera_poses_from_ground_truth(clip)


# --------------------------------------------------------------------------- product / oracle
def test_product_round_trips_exactly(oracle):
    back = CameraPoses.from_table(oracle.to_table())
    for name in ("view", "frame", "model", "width", "height"):
        assert np.array_equal(getattr(back, name), getattr(oracle, name)), name
    assert np.array_equal(back.params, oracle.params, equal_nan=True)
    assert np.array_equal(back.T_world_cam, oracle.T_world_cam)
    assert back.devices == oracle.devices and back.source == "gt"
    assert back.ground_normal == [0.0, 0.0, 1.0] and back.ground_offset == 0.0


def test_product_refuses_bad_shapes(oracle):
    with pytest.raises(ProductSchemaError, match="params"):
        CameraPoses(**{**_fields(oracle), "params": oracle.params[:, :8]})
    dup = _fields(oracle)
    dup["frame"] = np.full_like(oracle.frame, -1)
    with pytest.raises(ProductSchemaError, match="duplicate"):
        CameraPoses(**dup)


def test_oracle_matches_ground_truth(clip, oracle):
    gt = read_ground_truth(clip)
    exo = [str(v) for v, k in zip(gt.cameras.view, gt.cameras.kind) if k == "exo"]
    assert oracle.views()[: len(exo)] == exo
    assert set(oracle.views()) == set(gt.cameras.view.tolist())
    frames = gt.frames
    for view in oracle.views():
        expect = [-1] if view in exo else frames.tolist()
        assert oracle.frames_of(view).tolist() == expect, view
    # A posed camera projects a GT joint where gt/joints2d says (same lens, same pose): 1e-6 px is
    # float64 rounding of the two equal computations.
    j2d = gt.joints2d
    i = int(np.flatnonzero(np.isfinite(j2d.joints[:, 0, 0]))[0])
    view, frame, person = str(j2d.view[i]), int(j2d.frame[i]), int(j2d.person_id[i])
    joint = gt.joints3d.joints[(gt.joints3d.person_id == person) & (gt.joints3d.frame == frame)][0, 0]
    pixel = oracle.posed_camera(view, frame).world_to_pixel(joint[None])[0]
    assert np.abs(pixel - j2d.joints[i, 0]).max() < 1e-6
    # exo: frame is ignored
    assert np.array_equal(oracle.posed_camera(exo[0], 7).T_cam_world, oracle.posed_camera(exo[0], -1).T_cam_world)
    with pytest.raises(KeyError, match="unknown view"):
        oracle.posed_camera("cam99", 1)
    with pytest.raises(KeyError, match="frame 99999"):
        oracle.posed_camera("aria01/rgb", 99999)


def test_device_head_positions_is_the_slam_midpoint(clip, oracle):
    gt = read_ground_truth(clip)
    frames, heads = device_head_positions(oracle, "aria01")
    assert frames.tolist() == gt.frames.tolist()
    left = np.stack([gt.T_world_cam("aria01/left", int(f))[:3, 3] for f in frames])
    right = np.stack([gt.T_world_cam("aria01/right", int(f))[:3, 3] for f in frames])
    assert np.abs(heads - (left + right) / 2).max() < 1e-12  # exact up to rounding
    # the Aria device frame is the left SLAM camera, so the midpoint is within the rig's few cm
    rows = gt.device_poses.device == "aria01"
    assert np.linalg.norm(heads - gt.device_poses.T_world_device[rows][:, :3, 3], axis=1).max() < 0.15


def test_evaluator_is_zero_for_the_oracle_and_sees_a_bad_camera(clip, oracle):
    scores = evaluate_camera_poses(oracle, clip)
    assert set(scores) == set(KEYS)
    assert max(scores.values()) < 1e-6  # identical poses: only rounding of the Umeyama fit
    # Move one exo camera by 10 cm: its error shows up (the other cameras fix the alignment);
    # 10 cm shifts the 4+-camera rig fit by a fraction, so > 5 cm remains on the moved camera.
    fields = _fields(oracle)
    T = fields["T_world_cam"].copy()
    T[0, :3, 3] += [0.1, 0.0, 0.0]
    errors = camera_pose_errors(CameraPoses(**{**fields, "T_world_cam": T}), clip)
    assert errors["position_m"][0] > 0.05


# --------------------------------------------------------------------------- solver: workplace
@pytest.mark.parametrize("vio_source", ["calib", "mps"])
def test_solve_from_workplace_recovers_ground_truth(clip, tmp_path, vio_source):
    if vio_source == "mps":  # tagging_s01 is in the release layout, which has no MPS output
        clip = mps_clip_dir()
    workplace = workplace_from_gt(clip, tmp_path / "workplace", S_RANDOM)
    config = CameraPosesSettings(colmap_workplace_dir=str(workplace), vio_source=vio_source)
    poses, report = solve_camera_poses_with_report(clip, config)
    assert poses.source == "colmap_workplace" and report.vio_source == vio_source
    assert report.missing_exo == [] and report.head_check_passed
    # The acceptance bars; exact SfM input leaves only the simulated VIO drift (~mm) and the
    # ground fit on 1 cm noise (< 0.1 deg, < 2 mm), far below them.
    scores = evaluate_camera_poses(poses, clip)
    assert scores["camera_rotation_error_deg_median"] <= 0.2
    assert scores["camera_position_error_m_median"] <= 0.02
    assert scores["ego_rotation_error_deg_max"] <= 0.5
    assert scores["ego_position_error_m_max"] <= 0.03
    # Without any rig alignment too: metric scale from VIO and the ground at z = 0, z up.
    gt = camera_poses_from_ground_truth(clip)
    exo = [v for v in gt.views() if gt.is_static(v)]
    heights = np.array([poses.pose(v)[2, 3] - gt.pose(v)[2, 3] for v in exo])
    assert np.abs(heights).max() < 0.01  # ground plane fit on 1 cm noise: a few mm
    ups = np.array([poses.pose(v)[:3, :3].T[:, 2] @ gt.pose(v)[:3, :3].T[:, 2] for v in exo])
    assert np.degrees(np.arccos(np.clip(ups, -1, 1))).max() < 0.2  # gravity direction per camera
    for device, info in poses.devices.items():
        assert info["registered_frames"] == len(gt.frames_of(f"{device}/rgb")[::2])
        assert info["inlier_ratio"] == 1.0
        assert abs(report.device_scale[device] - 1.0) < 1e-3  # both VIO worlds are metric
    # The product round-trips and every camera poses.
    back = CameraPoses.from_table(poses.to_table())
    assert np.array_equal(back.T_world_cam, poses.T_world_cam)
    assert back.posed_camera("aria01/left", int(gt.frames_of("aria01/left")[0])).width > 0


def test_unregistered_exo_camera_is_named(clip, tmp_path):
    workplace = workplace_from_gt(clip, tmp_path / "workplace", S_RANDOM, drop=("cam02",))
    config = CameraPosesSettings(colmap_workplace_dir=str(workplace))
    with pytest.raises(SfmError, match="cam02"):
        solve_camera_poses(clip, config)
    # Allowed explicitly: the camera is left out and reported, never given a made-up pose.
    poses, report = solve_camera_poses_with_report(
        clip, CameraPosesSettings(colmap_workplace_dir=str(workplace), require_all_exo=False))
    assert "cam02" not in poses.views() and report.missing_exo == ["cam02"]
    errors = camera_pose_errors(poses, clip)
    assert np.all(np.isinf(errors["position_m"][errors["view"] == "cam02"]))  # counted as failed


def test_device_with_too_few_registered_frames_is_named(clip, tmp_path):
    # a workplace holding 5 RGB frames per device: below the 10 required (align_device)
    num_frames = len(camera_poses_from_ground_truth(clip).frames_of("aria01/rgb"))
    workplace = workplace_from_gt(clip, tmp_path / "workplace", S_RANDOM, ego_step=-(-num_frames // 5))
    with pytest.raises(AlignmentError, match="aria01: only 5 of 5 frames"):
        solve_camera_poses(clip, CameraPosesSettings(colmap_workplace_dir=str(workplace), ego_frame_step=1))


def test_no_ground_points_is_an_error(clip, tmp_path):
    workplace = workplace_from_gt(clip, tmp_path / "workplace", S_RANDOM, floor_points=0)
    with pytest.raises(GroundPlaneError, match="no ground plane|at least 3"):
        solve_camera_poses(clip, CameraPosesSettings(colmap_workplace_dir=str(workplace)))


def test_bad_settings_are_refused(clip):
    with pytest.raises(CameraPosesError, match="source"):
        solve_camera_poses(clip, CameraPosesSettings(source="magic"))
    with pytest.raises(CameraPosesError, match="ego_frame_step"):
        solve_camera_poses(clip, CameraPosesSettings(ego_frame_step=0))


def _fields(product: CameraPoses) -> dict:
    import dataclasses

    return {f.name: getattr(product, f.name) for f in dataclasses.fields(product)}


def test_the_solve_runs_on_one_blas_thread_whatever_the_process_allows(monkeypatch):
    """The rig BA's flat valley let threaded BLAS move fencing_s02 by 0.015 deg between thread
    settings (docs/camera-poses.md): every stage runs inside one BLAS thread, and the process's
    own setting comes back after."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from eh_core.calibration import solve

    seen = {}

    def stages(manifest_or_capture_dir, config):
        seen["threads"] = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        return "poses", "report"

    monkeypatch.setattr(solve, "_solve_with_report", stages)
    with threadpool_limits(limits=2, user_api="blas"):
        before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        assert solve.solve_camera_poses_with_report("any clip") == ("poses", "report")
        after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert seen["threads"] and all(n == 1 for n in seen["threads"])
    assert after == before
