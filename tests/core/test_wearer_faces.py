"""The wearers' face keypoints as rig BA observations (``eh_core.calibration.wearer_faces`` and
``rig_ba``'s face block), on the synthetic rig of ``tests/rig_scene.py``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eh_core.calibration import rig_ba
from eh_core.calibration.alignment import Similarity
from eh_core.calibration.wearer_faces import (
    ExoCamera,
    FaceObservations,
    Skeletons,
    associate,
    face_points,
    fit_offsets,
)
from eh_core.cameras.transforms import invert_rigid
from tests.rig_scene import rgb_lens, rig_scene

# nose, eyes, ears in the RGB camera's frame (x right, y down, z forward): the glasses sit ~3 cm
# above and in front of the eyes; the values of the synthetic people, rounded
OFFSETS = np.array([[0.038, -0.059, -0.005], [0.004, -0.027, -0.027], [0.001, -0.091, -0.025],
                    [0.029, 0.016, -0.114], [0.018, -0.133, -0.116]])


def _faces(exo, devices, S_true, sigma_px=0.3, seed=0):
    """Every device's face keypoints seen by every exo camera, as FaceObservations (COLMAP pixels)
    and as the estimator's Skeletons (project's pixels, confidence 0.9, box 60 px high)."""
    rng = np.random.default_rng(seed)
    lens = rgb_lens()[0]
    observations, views, frames, boxes, faces = {}, [], [], [], []
    for d, (T_vio_cam, _) in devices.items():
        X = face_points(T_vio_cam, S_true[d], OFFSETS)  # (T, 5, 3)
        items = []
        for c, T in exo.items():
            for t in range(len(T_vio_cam)):
                uv = lens.project(X[t] @ T[:3, :3].T + T[:3, 3])
                if not np.isfinite(uv).all() or not lens.is_in_image(uv).all():
                    continue
                uv = uv + rng.normal(0, sigma_px, uv.shape)
                items += [(c, t, k, uv[k] + 0.5) for k in range(5)]
                views.append(c), frames.append(t)
                centre = uv.mean(axis=0)
                boxes.append([centre[0] - 20, centre[1] - 10, centre[0] + 20, centre[1] + 50])
                faces.append(np.c_[uv, np.full(5, 0.9)])
        c, t, k, uv = zip(*items)
        observations[d] = FaceObservations(np.array(c), np.array(t), np.array(k), np.array(uv),
                                           np.full(len(uv), sigma_px))
    skeletons = Skeletons(np.array(views), np.array(frames), np.array(boxes, float), np.array(faces))
    return observations, skeletons


@pytest.mark.parametrize("gravity_metric", [False, True])
def test_face_block_jacobian_is_the_derivative_of_its_residuals(gravity_metric):
    """The face residuals' chain rule (camera pose, device similarity, offsets) against scipy's
    3-point finite differences, away from the solution; the face columns must not be empty."""
    from scipy.optimize._numdiff import approx_derivative

    points, exo, exo_obs, devices, S_true = rig_scene()
    faces, _ = _faces(exo, devices, S_true)
    data = rig_ba.rig_data(exo_obs, devices, faces)
    layout = rig_ba.rig_layout(data, len(points), gravity_metric)
    assert layout.face_devices == ("aria01", "aria02")
    S_init = {"aria01": Similarity.identity(),
              "aria02": Similarity(1.01, Rotation.from_euler("xz", [0.5, 40], degrees=True).as_matrix(),
                                   S_true["aria02"].t + 0.02)}
    x = rig_ba.pack(layout, points + 0.01, exo, S_init, {d: OFFSETS + 0.01 for d in devices})
    analytic = rig_ba.jacobian(x, layout, data, S_init["aria01"])
    numeric = approx_derivative(lambda p: rig_ba.residuals(p, layout, data, S_init["aria01"]).ravel(), x,
                                method="3-point", sparsity=rig_ba.jac_sparsity(layout, data))
    scale = abs(numeric).max()
    assert abs(analytic - numeric).max() < 1e-6 * scale
    face_rows = slice(2 * layout.first_face_observation, None)
    assert abs(analytic[face_rows, layout.off_faces:]).max() > 1e-3 * scale  # offsets
    assert abs(analytic[face_rows, layout.off_dev:layout.off_pts]).max() > 1e-3 * scale  # aria02's similarity


def test_faces_are_assigned_to_their_wearer_and_offsets_recovered():
    """Under a rig 3 cm / 0.2 deg off, every face goes to its own wearer (none to the other), and
    the offsets fitted with the rig held (at the truth) come back within 1 cm from zeros."""
    points, exo, exo_obs, devices, S_true = rig_scene()
    truth, skeletons = _faces(exo, devices, S_true)
    rng = np.random.default_rng(2)
    off = {}
    for c, T in exo.items():
        T = T.copy()
        T[:3, :3] = Rotation.from_euler("z", 0.2, degrees=True).as_matrix() @ T[:3, :3]
        T[:3, 3] += rng.normal(0, 0.03, 3)
        off[c] = ExoCamera(T, exo_obs[c].lens)
    state = {d: (np.arange(len(devices[d][0])), devices[d][0], S_true[d], np.zeros((5, 3))) for d in devices}
    found = associate(skeletons, off, state)
    for d in devices:
        assert len(found[d]) >= 0.9 * len(truth[d]), d  # few are lost to the ambiguity rule
        key = {(c, t, k): uv for c, t, k, uv in zip(truth[d].cameras, truth[d].frame_rows, truth[d].keypoints,
                                                    truth[d].uv)}
        for c, t, k, uv in zip(found[d].cameras, found[d].frame_rows, found[d].keypoints, found[d].uv):
            np.testing.assert_allclose(key[(c, t, k)], uv, atol=1e-9)  # its own wearer's keypoint
    held = {c: ExoCamera(T, exo_obs[c].lens) for c, T in exo.items()}
    fitted = fit_offsets(found["aria02"], held, devices["aria02"][0], S_true["aria02"], np.zeros((5, 3)))
    assert np.abs(fitted - OFFSETS).max() < 0.01  # 0.3 px on a ~100 px focal length 6 m away: ~2 cm per keypoint


def test_an_ambiguous_face_is_skipped():
    """Two wearers in one line of sight of a camera: their faces are not assigned there."""
    _, exo, exo_obs, devices, S_true = rig_scene()
    _, skeletons = _faces(exo, devices, S_true)
    cam = "cam01"
    cameras = {cam: ExoCamera(exo[cam], exo_obs[cam].lens)}
    T = devices["aria01"][0]
    behind = T.copy()  # aria02 stands 1 m behind aria01, on cam01's ray through aria01's glasses
    ray = S_true["aria01"].apply(T[:, :3, 3]) - invert_rigid(exo[cam])[:3, 3]
    behind[:, :3, 3] = S_true["aria02"].inverse().apply(S_true["aria01"].apply(T[:, :3, 3])
                                                        + ray / np.linalg.norm(ray, axis=1, keepdims=True))
    state = {"aria01": (np.arange(len(T)), T, S_true["aria01"], np.zeros((5, 3))),
             "aria02": (np.arange(len(T)), behind, S_true["aria02"], np.zeros((5, 3)))}
    found = associate(skeletons, cameras, state)
    assert "aria01" not in found and "aria02" not in found


def test_faces_fix_the_exo_ambiguity_of_points_at_one_depth():
    """Exo cameras that see only far points (a wall 10 m behind the scene) and start slid 10 cm
    sideways and turned to compensate (the translation / rotation ambiguity) stay off without the
    faces; with the wearers' faces (1-8 m from each camera) they come back within 1.5 cm."""
    points, exo, exo_obs, devices, S_true = rig_scene()
    rng = np.random.default_rng(4)
    exo_init = {}
    for c, T in exo.items():
        slide = T[:3, :3].T @ np.array([0.10, 0.0, 0.0])  # 10 cm along the camera's x, in the world
        centre = invert_rigid(T)[:3, 3] + slide
        turn = Rotation.from_rotvec(T[:3, :3].T @ np.array([0.0, -0.10 / 6.0, 0.0])).as_matrix()  # d / D at 6 m
        R_cam_world = T[:3, :3] @ turn.T
        start = np.eye(4)
        start[:3, :3], start[:3, 3] = R_cam_world, -R_cam_world @ centre
        exo_init[c] = start
    far = {}
    for c, o in exo_obs.items():  # keep each camera's farthest third of its points only: one depth band
        depth = (points[o.point_rows] @ exo[c][:3, :3].T + exo[c][:3, 3])[:, 2]
        keep = depth > np.quantile(depth, 0.67)
        far[c] = rig_ba.Observations(o.lens, o.point_rows[keep], o.uv[keep])
    faces, _ = _faces(exo, devices, S_true, seed=5)
    S_init = {d: S_true[d] for d in devices}
    noisy = points + rng.normal(0, 0.01, points.shape)

    def worst(solution):
        return max(np.linalg.norm(invert_rigid(solution.T_cam_world[c])[:3, 3] - invert_rigid(T)[:3, 3])
                   for c, T in exo.items())

    with_faces = rig_ba.bundle_adjust_rig(noisy, exo_init, far, devices, S_init, faces=faces, max_nfev=60)
    plain = rig_ba.bundle_adjust_rig(noisy, exo_init, far, devices, S_init, max_nfev=60)
    assert with_faces.num_observations["faces"] > 0.9 * sum(len(f) for f in faces.values())
    assert worst(with_faces) < 0.015, worst(with_faces)
    assert np.abs(with_faces.face_offsets["aria02"] - OFFSETS).max() < 0.01
    assert worst(plain) > 2 * worst(with_faces)


def test_face_agreement_is_at_the_noise_level_for_gt_and_names_a_slid_camera():
    """``face_agreement`` on the sample clip (tagging_s01, its shipped keypoints): gt poses give
    1.15-1.23 expected errors per camera (1.18 is a unit 2D Gaussian's median norm); cam03 slid
    5 cm along its image x (and turned to keep the scene 5 m away in place, the ambiguity the
    check is for) reads above the asset's 1.5 bar, the other cameras stay below it."""
    from eh_core.camera_poses import STATIC_FRAME, camera_poses_from_ground_truth
    from eh_core.calibration.wearer_faces import face_agreement
    from eh_core.capture.estimates import read_keypoints2d
    from tests.synthetic_clips import SAMPLE

    gt = camera_poses_from_ground_truth(SAMPLE)
    exo = [str(v) for v, f in zip(gt.view, gt.frame) if f == STATIC_FRAME]
    skeletons = Skeletons.from_keypoints2d(read_keypoints2d(SAMPLE), exo)
    clean = face_agreement(gt, skeletons)
    assert clean["face_observations"] > 2000
    assert all(clean[f"face_error_median_sigmas_{c}"] < 1.35 for c in exo), clean
    i = int(np.flatnonzero((gt.view == "cam03") & (gt.frame == STATIC_FRAME))[0])
    T = gt.T_world_cam[i].copy()  # camera -> world
    T[:3, 3] += T[:3, 0] * 0.05
    T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec([0.0, -0.05 / 5.0, 0.0]).as_matrix()
    slid = gt.T_world_cam.copy()
    slid[i] = T
    moved = face_agreement(dataclasses.replace(gt, T_world_cam=slid), skeletons)
    assert moved["face_error_median_sigmas_cam03"] > 1.5, moved
    assert all(moved[f"face_error_median_sigmas_{c}"] < 1.35 for c in exo if c != "cam03"), moved
