"""Points inside the camera ring from the ego RGB frames (``eh_core.calibration.floor_points``): triangulated
under known poses, found in the exo images by guided matching, and their effect on the rig BA."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import Similarity, rotation_error_deg
from eh_core.calibration.floor_points import FloorPointsSettings, PosedImage, floor_points, match_frame_pairs
from eh_core.calibration.rig_ba import Observations, bundle_adjust_rig
from eh_core.cameras.transforms import invert_rigid
from tests.rig_scene import look_at, rgb_lens


def _scene(seed=0, noise_px=0.3):
    """Floor points (z = 0, r < 3 m, each with its own SIFT-like descriptor), a person-height blob
    of points (z 0.8-1.8 m, must be dropped), 3 exo cameras on a 6 m ring, 2 devices walking a 2 m
    circle at 1.6 m looking down and ahead. Keypoints: projections + noise, descriptors + noise,
    plus random distractors."""
    rng = np.random.default_rng(seed)
    camera, lens = rgb_lens()
    floor = np.c_[rng.uniform(-3, 3, (900, 2)), np.zeros(900)]
    floor = floor[np.linalg.norm(floor[:, :2], axis=1) < 3.0]
    body = rng.uniform([-0.3, -0.3, 0.8], [0.3, 0.3, 1.8], (150, 3))
    points = np.r_[floor, body]
    desc = rng.uniform(0, 1, (len(points), 128)).astype(np.float32)
    desc *= 512 / np.linalg.norm(desc, axis=1, keepdims=True)  # COLMAP's uint8 scale (norm ~512)

    def image(name, T, time=0):
        X_cam = points @ T[:3, :3].T + T[:3, 3]
        uv = camera.project(X_cam)
        seen = np.flatnonzero(camera.is_in_image(uv) & np.all(np.isfinite(uv), axis=1))
        kp = uv[seen] + rng.normal(0, noise_px, (seen.size, 2)) + 0.5  # project -> COLMAP pixels
        d = desc[seen] + rng.normal(0, 15, (seen.size, 128)).astype(np.float32)
        junk = 80
        kp = np.r_[kp, rng.uniform(0, camera.width, (junk, 2))]
        d = np.r_[d, rng.uniform(0, 512 / np.sqrt(128 / 3), (junk, 128)).astype(np.float32)]
        return PosedImage(name, T, lens, kp, d.astype(np.float32), time), seen

    exo_T = {f"cam{k + 1:02d}": look_at(np.array([6 * np.cos(a), 6 * np.sin(a), 2.5]), np.array([0.0, 0.0, 0.0]))
             for k, a in enumerate((0.3, 2.4, 4.4))}
    exo = [image(c, T)[0] for c, T in exo_T.items()]
    rgb, T_vio_cam = [], {}
    for j, d in enumerate(("aria01", "aria02")):
        Ts = []
        for k in range(25):
            a = 2 * np.pi * k / 50 + 2 * j
            centre = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 1.6])
            ahead = np.array([np.cos(a + 1.8), np.sin(a + 1.8), 0.0])
            T = look_at(centre, centre + 2.0 * ahead + [0, 0, -1.6])
            Ts.append(invert_rigid(T))
            rgb.append(image(f"{d}/rgb/{k:05d}.jpg", T, time=k)[0])
        T_vio_cam[d] = np.array(Ts)
    return points, len(floor), exo_T, exo, rgb, T_vio_cam, lens


def test_floor_points_are_triangulated_and_found_in_the_exo_images():
    points, n_floor, exo_T, exo, rgb, _, _ = _scene()
    found = floor_points(rgb, exo, FloorPointsSettings())
    # ~300 floor points are seen by the frames; 100 is a floor far below the ~2/3 found.
    assert len(found.points) > 100, found.figures
    nearest = np.argmin(np.linalg.norm(found.points[:, None] - points[None], axis=2), axis=1)
    assert np.all(nearest < n_floor)  # no point on the "person" (z > 0.8 m, above the height cut)
    # 0.3 px keypoint noise in a 256 px fisheye (~0.25 deg) at triangulation angles from 2 deg,
    # 2-5 m away: depth errors of cm (measured: median 8 mm, 90% within 2.4 cm, max 13 cm; the
    # rig BA refines these points). Bars ~2x above: median 1.5 cm, 90% within 4 cm.
    error = np.linalg.norm(found.points - points[nearest], axis=1)
    assert np.median(error) < 0.015 and np.mean(error < 0.04) > 0.9, np.percentile(error, [50, 90, 100])
    camera, _ = rgb_lens()
    for e, (rows, uv) in found.exo.items():  # exo observations are the right points (noise 0.3 px)
        T = exo[e].T_cam_world
        truth = camera.project(points[nearest[rows]] @ T[:3, :3].T + T[:3, 3]) + 0.5
        # ``nearest`` names the true point of a triangulated one cm off, which a neighbour can win:
        # 95% (not all) within 1.5 px (~5 keypoint sigmas).
        assert np.mean(np.linalg.norm(uv - truth, axis=1) < 1.5) > 0.95, e
    assert sum(len(r) for r, _ in found.exo.values()) > 150, found.figures


def test_frame_matches_given_once_serve_later_poses():
    """The rounds find the RGB frames' matches once (descriptors only) and pass them in: under
    other poses the result equals a call that matches again, and wrong matches are not ignored."""
    _, _, _, exo, rgb, _, _ = _scene()
    config = FloorPointsSettings()
    pairs = match_frame_pairs(rgb, config.frame_offsets, config.ratio)
    shift = np.eye(4)
    shift[:3, 3] = [0.002, -0.001, 0.001]  # every frame 2 mm off: another round's poses
    moved = [PosedImage(im.name, im.T_cam_world @ shift, im.lens, im.keypoints, im.descriptors, im.time) for im in rgb]
    fresh, given = floor_points(moved, exo, config), floor_points(moved, exo, config, pairs=pairs)
    assert fresh.figures == given.figures and fresh.figures["points"] > 100
    assert np.array_equal(fresh.points, given.points)
    assert fresh.exo.keys() == given.exo.keys()
    assert all(np.array_equal(fresh.exo[e][0], given.exo[e][0]) for e in fresh.exo)
    assert floor_points(moved, exo, config, pairs=[]).figures["points"] == 0  # the given matches are used


def test_floor_points_pin_an_exo_camera_the_model_points_cannot():
    """cam03 sees none of the model's (wall) points, as the worst sample-clip camera sees few:
    the rig BA leaves it where it started (0.5 deg / 5 cm off); with the ring points it is pinned."""
    points, n_floor, exo_T, exo, rgb, T_vio_cam, lens = _scene(seed=1)
    rng = np.random.default_rng(2)
    camera, _ = rgb_lens()
    walls = np.c_[9 * np.cos(t := rng.uniform(0, 2 * np.pi, 800)), 9 * np.sin(t), rng.uniform(0, 3, 800)]

    def observe(T):
        uv = camera.project(walls @ T[:3, :3].T + T[:3, 3])
        rows = np.flatnonzero(camera.is_in_image(uv) & np.all(np.isfinite(uv), axis=1))
        return rows, uv[rows] + rng.normal(0, 0.3, (rows.size, 2)) + 0.5

    exo_obs = {c: Observations(lens, *observe(T)) if c != "cam03" else
               Observations(lens, np.zeros(0, np.int64), np.zeros((0, 2))) for c, T in exo_T.items()}
    devices = {}
    for d, Ts in T_vio_cam.items():
        rows, uv, frame_rows = [], [], []
        for k, T in enumerate(Ts):
            r, p = observe(invert_rigid(T))
            rows.append(r), uv.append(p), frame_rows.append(np.full(r.size, k))
        devices[d] = (Ts, Observations([lens] * len(Ts), np.concatenate(rows), np.concatenate(uv),
                                       np.concatenate(frame_rows)))
    S_init = {d: Similarity.identity() for d in devices}
    exo_init = {}
    for c, T in exo_T.items():
        T = T.copy()
        T[:3, :3] = Rotation.from_euler("z", 0.5, degrees=True).as_matrix() @ T[:3, :3]
        T[:3, 3] += [0.03, -0.03, 0.02]
        exo_init[c] = T

    def cam03_error(solution):
        T = solution.T_cam_world["cam03"]
        return (rotation_error_deg(T[:3, :3], exo_T["cam03"][:3, :3]),
                np.linalg.norm(invert_rigid(T)[:3, 3] - invert_rigid(exo_T["cam03"])[:3, 3]))

    without = bundle_adjust_rig(walls, exo_init, exo_obs, devices, S_init)
    rot, pos = cam03_error(without)
    assert rot > 0.4 and pos > 0.03, (rot, pos)  # unconstrained: still at the start (0.5 deg, ~5 cm)

    exo_init_images = [PosedImage(im.name, exo_init[im.name], lens, im.keypoints, im.descriptors) for im in exo]
    found = floor_points(rgb, exo_init_images)  # the start is off by ~1-2 px in these 256 px lenses
    n0 = len(walls)
    for e, (rows, uv) in found.exo.items():
        c = exo[e].name
        o = exo_obs[c]
        exo_obs[c] = Observations(lens, np.r_[o.point_rows, n0 + rows], np.r_[o.uv, uv])
    device_of = [im.name.split("/")[0] for im in rgb]
    frame_of = [int(im.time) for im in rgb]
    for i, (rows, uv) in found.ego.items():
        Ts, o = devices[device_of[i]]
        devices[device_of[i]] = (Ts, Observations(o.lens, np.r_[o.point_rows, n0 + rows], np.r_[o.uv, uv],
                                                  np.r_[o.frame_rows, np.full(len(rows), frame_of[i])]))
    with_ring = bundle_adjust_rig(np.r_[walls, found.points], exo_init, exo_obs, devices, S_init)
    rot, pos = cam03_error(with_ring)
    # 0.3 px noise, floor points seen in a 256 px lens 6 m away: 0.02-0.07 deg / 3.6-7.1 mm on
    # seeds 1-3 (measured); 0.15 deg / 1.5 cm leave ~2x margin and are 3x below the start.
    assert rot < 0.15 and pos < 0.015, (rot, pos, found.figures)
