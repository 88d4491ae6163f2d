"""A synthetic rig for the rig bundle adjustment's tests: 256 px Aria RGB lenses, static exo
cameras on a ring and walking devices, with exact correspondences plus pixel noise."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import Similarity
from eh_core.calibration.rig_ba import Observations
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.cameras.posed import PosedCamera
from eh_core.cameras.readers import camera_to_colmap
from eh_core.cameras.transforms import invert_rigid
from eh_core.synth.rig import SIZE_PRESETS, aria_rig


def rgb_lens():
    model = aria_rig(0, 0, SIZE_PRESETS["sample"]).models["rgb"]  # 256 px Aria RGB, as in the sample clips
    name, params = camera_to_colmap(model)
    return model, ColmapLens(name, model.width, model.height, np.asarray(params))


def look_at(centre, target):
    """T_cam_world (4, 4) of an upright camera at ``centre`` looking at ``target``: the pose of
    ``PosedCamera.look_at`` (the lens plays no part in it)."""
    return np.array(PosedCamera.look_at(rgb_lens()[0], centre, target).T_cam_world)


def rig_scene(seed=0, noise_px=0.3):
    """3 static cameras and 2 walking devices (15 frames each) around a cloud of points. World =
    device 1's VIO; device 2's VIO world is turned about z (gravity) and shifted, as Aria's are."""
    rng = np.random.default_rng(seed)
    camera, lens = rgb_lens()
    points = rng.uniform([-4, -4, 0], [4, 4, 2.5], (600, 3))
    target = np.array([0.0, 0.0, 1.0])
    exo = {f"cam{k + 1:02d}": look_at(np.array([6 * np.cos(a), 6 * np.sin(a), 2.0]), target)
           for k, a in enumerate((0.3, 2.4, 4.4))}
    S_true = {"aria01": Similarity.identity(),
              "aria02": Similarity(1.0, Rotation.from_euler("z", 40, degrees=True).as_matrix(), np.array([1.5, -0.7, 0.3]))}

    def observe(T_cam_world):
        X_cam = (T_cam_world @ np.c_[points, np.ones(len(points))].T).T[:, :3]
        uv = camera.project(X_cam)
        rows = np.flatnonzero(camera.is_in_image(uv) & np.all(np.isfinite(uv), axis=1))
        return rows, uv[rows] + rng.normal(0, noise_px, (rows.size, 2)) + 0.5  # project -> COLMAP pixels

    exo_obs = {c: Observations(lens, *observe(T)) for c, T in exo.items()}
    devices = {}
    for j, d in enumerate(S_true):
        T_vio_cam, rows, uv, frame_rows = [], [], [], []
        for k in range(15):
            a = 2 * np.pi * k / 15 + j
            centre = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 1.6])
            T_cam_world = look_at(centre, centre + [np.cos(a + 2.0), np.sin(a + 2.0), -0.1])
            T_vio_cam.append(invert_rigid(S_true[d].inverse().apply_to_poses(T_cam_world[None])[0]))
            r, p = observe(T_cam_world)
            rows.append(r), uv.append(p), frame_rows.append(np.full(r.size, k))
        devices[d] = (np.array(T_vio_cam),
                      Observations([lens] * 15, np.concatenate(rows), np.concatenate(uv), np.concatenate(frame_rows)))
    return points, exo, exo_obs, devices, S_true
