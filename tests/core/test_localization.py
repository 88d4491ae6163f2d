"""Ego-frame localization against an exo model and the joint VIO -> model alignment
(``eh_core.calibration``: localization, device_alignment, rig_ba), on synthetic correspondences and on a small synthetic clip."""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import AlignmentError, Similarity, rotation_error_deg
from eh_core.calibration.colmap_db import FrameFeatures
from eh_core.calibration.device_alignment import refine_device_alignment
from eh_core.calibration.localization import LocalizationSettings, ModelDescriptors, localize_frame, match_to_model
from eh_core.calibration.reconstruction import exo_observations
from eh_core.calibration.rig_ba import bundle_adjust_rig
from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.solve import solve_camera_poses_with_report
from eh_core.cameras.transforms import invert_rigid
from eh_core.evaluation.camera_poses import evaluate_camera_poses
from tests.rig_scene import look_at, rgb_lens, rig_scene


# --------------------------------------------------------------------------- synthetic matches
def _scene(num_frames=30, noise_px=0.3, outlier_fraction=0.2, starved=(), seed=0):
    """A walking camera (VIO poses in metres) looking at a cloud of points; the 'model' is that
    world under a random similarity. Frames in ``starved`` get 6 matches only (too few for PnP)."""
    rng = np.random.default_rng(seed)
    camera, lens = rgb_lens()
    points_vio = rng.uniform([-4, -4, 0], [4, 4, 2.5], (3000, 3))
    T_vio_cam = []
    for k in range(num_frames):
        a = 2 * np.pi * k / num_frames / 3
        centre = np.array([2.5 * np.cos(a), 2.5 * np.sin(a), 1.6]) + rng.normal(0, 0.02, 3)
        T_vio_cam.append(invert_rigid(look_at(centre, np.array([0.0, 0.0, 1.0]))))
    S_model_vio = Similarity(0.37, Rotation.from_rotvec(rng.normal(0, 1, 3)).as_matrix(), rng.normal(0, 3, 3))
    frames = []
    for k, T in enumerate(T_vio_cam):
        X_cam = (invert_rigid(T) @ np.c_[points_vio, np.ones(len(points_vio))].T).T[:, :3]
        uv = camera.project(X_cam)
        seen = np.flatnonzero(camera.is_in_image(uv) & np.all(np.isfinite(uv), axis=1))
        seen = rng.choice(seen, size=6 if k in starved else min(120, seen.size), replace=False)
        uv = uv[seen] + rng.normal(0, noise_px, (seen.size, 2)) + 0.5  # project -> COLMAP pixels
        bad = rng.random(seen.size) < outlier_fraction
        uv[bad] = rng.uniform(0, camera.width, (bad.sum(), 2))
        frames.append((uv, S_model_vio.apply(points_vio[seen])))
    return frames, np.array(T_vio_cam), lens, S_model_vio


def _localize_all(frames, lens, config=LocalizationSettings()):
    return [localize_frame(f"f{k}", uv, X, lens, config) for k, (uv, X) in enumerate(frames)]


def test_joint_alignment_recovers_the_similarity_and_uses_starved_frames():
    starved = (3, 11, 20)
    frames, T_vio_cam, lens, truth = _scene(starved=starved)
    locs = _localize_all(frames, lens)
    assert all(locs[k].T_cam_model is None for k in starved)  # 6 matches < min_inliers 15
    fit = refine_device_alignment("aria01", locs, T_vio_cam, [lens] * len(frames))
    assert set(fit.registered) == set(range(len(frames))) - set(starved)
    assert set(starved) <= set(fit.frames_used)  # their matches enter the joint fit all the same
    # 0.3 px noise over ~3000 matches: the similarity is determined far better than the
    # per-frame bars; 0.02 deg / 2 mm (in VIO metres) is ~10x the spread seen over seeds.
    S = fit.S_model_vio
    assert abs(S.scale / truth.scale - 1) < 1e-3
    assert rotation_error_deg(S.R, truth.R) < 0.02
    centres = T_vio_cam[:, :3, 3]
    assert np.max(np.linalg.norm(truth.inverse().apply(S.apply(centres)) - centres, axis=1)) < 2e-3
    # Residual RMS close to the 0.3 px * sqrt(2) noise: inliers only (outliers gated out).
    assert 0.3 < fit.rms_px < 0.6


def test_pnp_registers_a_clean_frame_exactly():
    frames, T_vio_cam, lens, truth = _scene(num_frames=5, noise_px=0.0, outlier_fraction=0.3)
    loc = localize_frame("f0", *frames[0], lens)
    T_model_cam_true = truth.apply_to_poses(invert_rigid(T_vio_cam[0]))  # T_cam_model
    assert loc.num_inliers >= 0.6 * loc.num_matches  # 30% outliers drawn
    # Noise-free matches: pose exact to solver precision (1e-6 deg / 1e-6 model units).
    assert rotation_error_deg(loc.T_cam_model[:3, :3], T_model_cam_true[:3, :3]) < 1e-4
    assert np.allclose(loc.T_cam_model[:3, 3], T_model_cam_true[:3, 3], atol=1e-5)


def test_too_few_registered_frames_raise_naming_the_device():
    frames, T_vio_cam, lens, _ = _scene(num_frames=12, starved=tuple(range(4)))
    with pytest.raises(AlignmentError, match="aria02"):
        refine_device_alignment("aria02", _localize_all(frames, lens), T_vio_cam, [lens] * 12, min_registered=10)


def test_ratio_test_is_against_another_point():
    rng = np.random.default_rng(1)
    base = rng.uniform(0, 100, (3, 128)).astype(np.float32)
    # Point 0 observed twice (near-identical descriptors), points 1 and 2 once each.
    model = ModelDescriptors(xyz=np.eye(3), point_ids=np.arange(3),
                             descriptors=np.r_[base[:1], base[:1] + 0.5, base[1:]],
                             point_index=np.array([0, 0, 1, 2]))
    query = FrameFeatures(keypoints=np.array([[10.0, 20.0], [30.0, 40.0]]),
                          descriptors=np.r_[base[:1] + 0.1, (base[1:2] + base[2:3]) / 2])
    uv, X, rows = match_to_model(query, model, ratio=0.8)
    # Keypoint 0 matches point 0 (its two descriptors must not fail the test); keypoint 1 is
    # halfway between points 1 and 2 and is ambiguous.
    assert np.array_equal(uv, [[10.0, 20.0]]) and np.array_equal(X, [[1.0, 0.0, 0.0]]) and rows.tolist() == [0]


# --------------------------------------------------------------------------- on a clip
@pytest.fixture(scope="module")
def solved():
    """A 12-frame, 2-person, 4-exo clip of the sample preset (256 px RGB), solved by SfM on the exo
    frames + localization of every RGB frame (~40 s of CPU)."""
    from eh_core.synth import synthesize

    folder = Path(tempfile.mkdtemp(prefix="eh-ego-reg-"))
    try:
        clip = synthesize(folder / "clip", "tagging", 3, frames=12, people=2, exo=4, size="sample")
        # 12 frames only (test time): 6 PnP-registered frames per device suffice to seed the
        # joint fit (the 60-frame clips register all 60, docs/camera-poses.md); 2 exo frames each.
        settings = dataclasses.replace(CameraPosesSettings(), source="sfm", work_dir=str(folder / "work"),
                                       exo_frames_per_camera=2, min_registered_frames=6)
        poses, report = solve_camera_poses_with_report(clip, settings)
        yield clip, poses, report, evaluate_camera_poses(poses, clip), folder / "work" / "model"
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_every_rgb_frame_is_localized_and_ego_poses_meet_the_bar(solved):
    clip, poses, report, scores, _ = solved
    assert report.registered_exo == report.exo_cameras
    for device, frames in report.ego_images.items():
        assert len(frames) == 12 and len(report.registered_ego[device]) >= 6, (device, report.registered_ego)
        assert report.ego_localization[device]["frames_used"] == 12
        assert report.ego_localization[device]["rms_px"] < 1.0  # fixed, exact lenses: sub-pixel
    # The acceptance bars for ego poses at every frame (0.5 deg / 3 cm).
    assert scores["ego_rotation_error_deg_max"] < 0.5, scores
    assert scores["ego_position_error_m_max"] < 0.03, scores
    assert report.bundle_adjustment["rms_px_exo"] < 1.0 and report.bundle_adjustment["rms_px_ego"] < 1.0
    # Exo poses: on the 60-frame clip the rig BA gives ~0.09 deg / 2.2 cm (docs/camera-poses.md,
    # just above the 2 cm bar); 4 exo cameras and 12 frames are weaker: 0.5 deg / 6 cm guards
    # against a gross failure (the exo-only SfM was off by 0.5 deg / 11 cm on the 60-frame clip).
    assert scores["camera_rotation_error_deg_median"] < 0.5, scores
    # The ground (support rule, docs/camera-poses.md): 6 mm off gt's floor and heads ~1.46 m on this
    # clip (the plane fitted to the walls was metres off); 3 cm is the asset's accuracy bar.
    assert scores["ground_height_error_m"] < 0.03, scores
    assert report.head_check_passed and 1.2 < report.head_height_median_m < 1.8, report.head_check_message
    assert scores["camera_position_error_m_median"] < 0.06, scores


# --------------------------------------------------------------------------- rig bundle adjustment
def test_rig_bundle_adjustment_with_gravity_aligned_metric_vio():
    """``gravity_metric``: device 2's VIO world enters by a yaw and a translation only (scale 1,
    z kept), and the solve recovers the scene from a start off by 0.3 deg tilt, 0.4 % scale and cm."""
    points, exo, exo_obs, devices, S_true = rig_scene()
    rng = np.random.default_rng(1)
    exo_init = {}
    for c, T in exo.items():  # start 0.2 deg / 3 cm off
        T = T.copy()
        T[:3, :3] = Rotation.from_rotvec(np.deg2rad(0.2) * Rotation.random(random_state=rng).as_rotvec() / np.pi).as_matrix() @ T[:3, :3]
        T[:3, 3] += rng.normal(0, 0.03, 3)
        exo_init[c] = T
    tilt = Rotation.from_euler("x", 0.3, degrees=True).as_matrix()
    S_init = {"aria01": Similarity.identity(),
              "aria02": Similarity(1.004, tilt @ S_true["aria02"].R, S_true["aria02"].t + 0.02)}
    solution = bundle_adjust_rig(points + rng.normal(0, 0.02, points.shape), exo_init, exo_obs, devices, S_init,
                                 gravity_metric=True)
    S = solution.S_world_vio["aria02"]
    assert S.scale == 1.0  # metric VIO: no scale parameter
    np.testing.assert_allclose(S.R[2], [0.0, 0.0, 1.0], atol=1e-12)  # a rotation about z only
    # 0.3 px noise, ~7400 ego and ~1800 exo observations; seeds 0-2 gave S within 0.006 deg /
    # 0.3 mm and exo cameras within 0.045 deg / 6 mm (256 px lenses 6 m away): bars ~3x above.
    assert rotation_error_deg(S.R, S_true["aria02"].R) < 0.02
    assert np.linalg.norm(S.t - S_true["aria02"].t) < 1e-3
    for c, T in exo.items():
        assert rotation_error_deg(solution.T_cam_world[c][:3, :3], T[:3, :3]) < 0.12, c
        assert np.linalg.norm(invert_rigid(solution.T_cam_world[c])[:3, 3] - invert_rigid(T)[:3, 3]) < 0.015, c
    assert solution.rms_px["exo"] < 0.6 and solution.rms_px["ego"] < 0.6  # ~0.3 px * sqrt(2)


def test_merged_exo_observations_are_one_per_camera_and_point(solved):
    """``ba_merge_exo_frames``: a static camera's frames see the static scene in the same pixels;
    merged, each (camera, point) is one observation, the median of its frames' keypoints."""
    model_dir = solved[-1]
    point_ids = np.array(sorted(pycolmap.Reconstruction(str(model_dir)).points3D), dtype=np.int64)
    pooled = exo_observations(model_dir, point_ids)
    merged = exo_observations(model_dir, point_ids, merge_frames=True)
    assert sorted(merged) == sorted(pooled) and pooled
    for group, (rows, uv) in pooled.items():
        m_rows, m_uv = merged[group]
        assert np.array_equal(m_rows, np.unique(rows))  # one per point, every point kept
        assert len(m_rows) < len(rows)  # 2 frames per camera in this clip: the static points repeat
        for k in (0, len(m_rows) // 2, len(m_rows) - 1):
            np.testing.assert_array_equal(m_uv[k], np.median(uv[rows == m_rows[k]], axis=0))


@pytest.mark.parametrize("gravity_metric", [False, True])
def test_rig_ba_jacobian_is_the_derivative_of_the_residuals(gravity_metric):
    """``rig_ba.jacobian`` (chain rule + the lens by central differences) against scipy's
    3-point finite differences of ``rig_ba.residuals`` over the whole problem, away from the
    solution (device 2 off by 0.5 deg tilt and 1 % scale, points by 1 cm): measured agreement
    ~2e-8 of the largest entry; the bar is 1e-6, well below what would move a fit."""
    from scipy.optimize._numdiff import approx_derivative

    from eh_core.calibration import rig_ba

    points, exo, exo_obs, devices, S_true = rig_scene()
    data = rig_ba.rig_data(exo_obs, devices)
    layout = rig_ba.rig_layout(data, len(points), gravity_metric)
    S_init = {"aria01": Similarity.identity(),
              "aria02": Similarity(1.01, Rotation.from_euler("xz", [0.5, 40], degrees=True).as_matrix(),
                                   S_true["aria02"].t + 0.02)}
    x = rig_ba.pack(layout, points + 0.01, exo, S_init)
    analytic = rig_ba.jacobian(x, layout, data, S_init["aria01"])
    numeric = approx_derivative(lambda p: rig_ba.residuals(p, layout, data, S_init["aria01"]).ravel(), x,
                                method="3-point", sparsity=rig_ba.jac_sparsity(layout, data))
    assert analytic.shape == numeric.shape == (2 * layout.num_observations, layout.num_params)
    scale = abs(numeric).max()
    assert abs(analytic - numeric).max() < 1e-6 * scale
    # the device block is where the similarity's chain rule lives: it must not be empty
    assert abs(analytic[:, layout.off_dev:layout.off_pts]).max() > 0.1 * scale


def test_rig_ba_with_the_analytic_jacobian_lands_where_finite_differences_do():
    """The same fit by either Jacobian: exo cameras within 0.005 deg / 0.5 mm of each other."""
    points, exo, exo_obs, devices, S_true = rig_scene()
    rng = np.random.default_rng(3)
    exo_init = {c: T.copy() for c, T in exo.items()}
    for T in exo_init.values():
        T[:3, 3] += rng.normal(0, 0.02, 3)
    S_init = {"aria01": Similarity.identity(),
              "aria02": Similarity(1.003, S_true["aria02"].R, S_true["aria02"].t + 0.02)}
    noisy = points + rng.normal(0, 0.01, points.shape)
    fd = bundle_adjust_rig(noisy, exo_init, exo_obs, devices, S_init)
    an = bundle_adjust_rig(noisy, exo_init, exo_obs, devices, S_init, analytic_jacobian=True)
    for c in exo:
        assert rotation_error_deg(fd.T_cam_world[c][:3, :3], an.T_cam_world[c][:3, :3]) < 0.005, c
        assert np.linalg.norm(invert_rigid(fd.T_cam_world[c])[:3, 3] - invert_rigid(an.T_cam_world[c])[:3, 3]) < 5e-4, c
    assert abs(fd.S_world_vio["aria02"].scale - an.S_world_vio["aria02"].scale) < 1e-4
