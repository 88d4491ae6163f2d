"""Exo cameras resected onto the wearers' faces (``eh_core.calibration.face_resection``) on the
sample clip tagging_s01: its gt poses and its shipped 2D keypoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from eh_core.calibration.face_resection import (
    FaceResectionSettings,
    _following,
    resect_exo_cameras,
    with_resection,
)
from eh_core.calibration.wearer_faces import Skeletons, product_rig
from eh_core.camera_poses import STATIC_FRAME, camera_poses_from_ground_truth
from eh_core.capture.estimates import read_keypoints2d
from tests.synthetic_clips import SAMPLE


def _floor_anchors(camera, lens_size, spacing=0.25):
    """(M, 3) floor points (z = 0) 2-12 m in front of ``camera`` and in its image: stand-ins for
    the SfM points a ring camera sees."""
    g = np.arange(-12.0, 12.0, spacing)
    X = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    X = np.c_[X, np.zeros(len(X))]
    Xc = X @ camera.T_cam_world[:3, :3].T + camera.T_cam_world[:3, 3]
    keep = (Xc[:, 2] > 2.0) & (np.linalg.norm(Xc, axis=1) < 12.0)
    uv = camera.model.project(Xc[keep])
    inside = np.isfinite(uv).all(1) & (uv >= 0).all(1) & (uv[:, 0] < lens_size[0]) & (uv[:, 1] < lens_size[1])
    return X[keep][inside]


@pytest.fixture(scope="module")
def rig():
    gt = camera_poses_from_ground_truth(SAMPLE)
    exo = [str(v) for v, f in zip(gt.view, gt.frame) if f == STATIC_FRAME]
    cameras, _ = product_rig(gt)
    anchors = {c: _floor_anchors(cam, (cam.lens.width, cam.lens.height)) for c, cam in cameras.items()}
    return gt, exo, cameras, anchors, Skeletons.from_keypoints2d(read_keypoints2d(SAMPLE), exo)


def _slid(gt, cameras, anchors, shifts):
    """gt with each camera of ``shifts`` (camera -> metres along its image x) moved along its
    valley: its anchors keep their bearings, as a SIFT-only solve would leave it."""
    T = gt.T_world_cam.copy()
    for i in np.flatnonzero(gt.frame == STATIC_FRAME):
        c = str(gt.view[i])
        if c in shifts:
            cam = cameras[c]
            along = cam.T_cam_world[:3, :3].T @ np.array([shifts[c], 0.0, 0.0])
            T[i] = np.linalg.inv(_following(cam, anchors[c], along))
    return dataclasses.replace(gt, T_world_cam=T)


def _centre_errors(poses, gt):
    out = {}
    for i in np.flatnonzero(poses.frame == STATIC_FRAME):
        j = int(np.flatnonzero((gt.view == poses.view[i]) & (gt.frame == STATIC_FRAME))[0])
        out[str(poses.view[i])] = float(np.linalg.norm(poses.T_world_cam[i, :3, 3] - gt.T_world_cam[j, :3, 3]))
    return out


def test_a_camera_slid_along_its_valley_comes_back_and_the_others_stay(rig):
    """cam03 slid 6 cm and cam05 -4 cm along the ring, each turned so its floor points keep their
    bearings: the faces bring both within 1.5 cm of gt and leave every camera within 1.5 cm."""
    gt, exo, cameras, anchors, skeletons = rig
    slid = _slid(gt, cameras, anchors, {"cam03": 0.06, "cam05": -0.04})
    before = _centre_errors(slid, gt)
    assert before["cam03"] > 0.055 and before["cam05"] > 0.035
    result = resect_exo_cameras(slid, skeletons, anchors)
    after = _centre_errors(with_resection(slid, result), gt)
    assert result.kept == [], result.kept
    assert max(after.values()) < 0.015, after
    assert result.shift_m["cam03"] > 0.04 and result.observations["cam03"] >= 200, result.figures()


def test_a_move_beyond_the_bounds_keeps_the_sift_pose(rig):
    """With a 1 cm bound, the 6 cm slide is not taken: cam03 keeps the pose it came with."""
    gt, exo, cameras, anchors, skeletons = rig
    slid = _slid(gt, cameras, anchors, {"cam03": 0.06})
    result = resect_exo_cameras(slid, skeletons, anchors, FaceResectionSettings(max_shift_m=0.01))
    assert "cam03" in result.kept
    moved = with_resection(slid, result)
    i = int(np.flatnonzero((slid.view == "cam03") & (slid.frame == STATIC_FRAME))[0])
    np.testing.assert_array_equal(moved.T_world_cam[i], slid.T_world_cam[i])
