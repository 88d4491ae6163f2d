"""Aria image orientation (issue 13): the release stores upright images, its calib files hold the
sensor lens. Checked against the official projection (``egohumans/lib/datasets/aria_camera.py``,
``AriaCamera.image_from_cam`` then ``get_aria_location``'s sensor -> upright rule), re-derived
here from its formula so the test does not share code with the implementation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eh_core.calibration.vio import read_ego_device
from eh_core.cameras.orientation import (
    sensor_params,
    sensor_to_upright_pixels,
    upright_params,
    upright_to_sensor_pixels,
)
from eh_core.capture import AriaFrameCalib, AriaStreamCalib, CaptureFormatError, aria_posed_cameras, read_manifest
from tests.capture_factory import write_capture

# A gen-1 Aria SLAM lens (sensor image 640 x 480) with every distortion term non-zero, so a
# swapped tangential or thin-prism coefficient shows up in the pixels.
SLAM = np.array([241.6, 318.2, 237.9, -0.0255, 0.0963, -0.0685, 0.0161, 0.0011, -0.0003,
                 4.1e-4, -2.7e-4, 6.3e-4, -1.1e-4, -3.9e-4, 2.2e-5])
RGB = np.array([610.9, 715.3, 703.8, 0.398, -0.421, 0.112, 1.21, -2.02, 0.93,
                3.3e-4, -5.1e-4, -4.7e-4, 1.3e-4, 6.6e-4, -9.0e-5])
SENSOR_SIZES = {"rgb": (1408, 1408), "left": (640, 480), "right": (640, 480)}
UPRIGHT_SIZES = {s: (h, w) for s, (w, h) in SENSOR_SIZES.items()}


def official_sensor_pixel(params: np.ndarray, p_cam: np.ndarray) -> np.ndarray:
    """The official per-point Fisheye624 projection (``AriaCamera.image_from_cam``), from its
    formula. One term differs: the official Python loop multiplies ``2 xr_yr p`` element-wise,
    which drops projectaria_tools' cross term ``2 p1 xr yr`` (``2 p0 xr yr`` in v); the C++ code it
    cites (``FisheyeRadTanThinPrism``) has it, and so do our model and this reference."""
    f, cu, cv = params[:3]
    k, (p0, p1), s = params[3:9], params[9:11], params[11:15]
    ab = p_cam[:2] / p_cam[2]
    r = np.hypot(*ab)
    th = np.arctan(r)
    radial = 1.0 + sum(k[i] * th ** (2 * (i + 1)) for i in range(6))
    xr = radial * (th / r if r > 1e-9 else 1.0) * ab
    n2 = xr @ xr
    uv = xr + 2.0 * xr * np.array([p0, p1]) * xr + n2 * np.array([p0, p1])
    # projectaria_tools' cross terms (see the docstring)
    uv += 2.0 * xr[::-1] * xr * np.array([p1, p0])
    uv[0] += s[0] * n2 + s[1] * n2 ** 2
    uv[1] += s[2] * n2 + s[3] * n2 ** 2
    return f * uv + np.array([cu, cv])


def official_upright_pixel(sensor_pixel: np.ndarray, upright_width: int) -> np.ndarray:
    """``get_aria_location``: ``(W_stored - y, x)``, pixel edges at integers. Our pixel centres
    are at integers, so the same image point is one pixel less in x."""
    return np.array([upright_width - sensor_pixel[1], sensor_pixel[0]]) - np.array([1.0, 0.0])


def _rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _frame_calib() -> AriaFrameCalib:
    streams = {}
    for i, (name, params) in enumerate((("rgb", RGB), ("left", SLAM), ("right", SLAM))):
        T = np.eye(4)
        T[:3, :3] = _rotation(i)
        T[:3, 3] = [0.1 * i, -0.2, 0.3]
        streams[name] = AriaStreamCalib(params.copy(), T)
    return AriaFrameCalib(**streams)


def test_optical_axis_of_an_upright_slam_image():
    """A 480x640 upright SLAM image: the optical axis lands at (479 - cv, cu), not at (cu, cv)."""
    calib = _frame_calib()
    cams = aria_posed_cameras(calib, UPRIGHT_SIZES, orientation="upright")
    T_world_cam = np.linalg.inv(calib.left.T_cam_world)
    on_axis = T_world_cam[:3, :3] @ [0.0, 0.0, 2.0] + T_world_cam[:3, 3]
    uv = cams["left"].world_to_pixel(on_axis)
    np.testing.assert_allclose(uv, [479 - SLAM[2], SLAM[1]], atol=1e-9)
    assert (cams["left"].width, cams["left"].height) == (480, 640)


@pytest.mark.parametrize("stream", ["rgb", "left", "right"])
def test_upright_cameras_match_the_official_formula(stream):
    calib = _frame_calib()
    cams = aria_posed_cameras(calib, UPRIGHT_SIZES, orientation="upright")
    rng = np.random.default_rng(7)
    T_cam_world = calib.stream(stream).T_cam_world
    # points in front of the sensor camera, up to ~60 degrees off axis
    p_cam = np.c_[rng.uniform(-1.5, 1.5, (40, 2)), rng.uniform(1.0, 4.0, 40)]
    p_world = (np.linalg.inv(T_cam_world) @ np.c_[p_cam, np.ones(40)].T).T[:, :3]
    ours = cams[stream].world_to_pixel(p_world)
    width = UPRIGHT_SIZES[stream][0]
    params = calib.stream(stream).intrinsics
    expected = np.array([official_upright_pixel(official_sensor_pixel(params, p), width) for p in p_cam])
    # 1e-6 px: both are closed-form evaluations of the same polynomial (float64 rounding only)
    np.testing.assert_allclose(ours, expected, atol=1e-6)
    # the sensor orientation keeps the calib file's meaning: the official sensor pixel
    sensor = aria_posed_cameras(calib, SENSOR_SIZES)[stream].world_to_pixel(p_world)
    np.testing.assert_allclose(sensor, [official_sensor_pixel(params, p) for p in p_cam], atol=1e-6)
    # and unprojecting an upright pixel gives the ray of the point
    origin, rays = cams[stream].pixel_to_ray(ours)
    to_point = p_world - origin
    cosine = np.sum(rays * to_point, axis=1) / np.linalg.norm(to_point, axis=1)
    assert np.all(cosine > 1 - 1e-10)


def test_param_and_pixel_conversions_invert_each_other():
    back = sensor_params(upright_params(SLAM, 480), 480)
    np.testing.assert_array_equal(back, SLAM)
    uv = np.array([[0.0, 0.0], [639.0, 479.0], [12.5, 300.25]])
    np.testing.assert_allclose(upright_to_sensor_pixels(sensor_to_upright_pixels(uv, 480), 480), uv)
    # the sensor's top-left pixel is the upright image's top-right one
    np.testing.assert_array_equal(sensor_to_upright_pixels(uv[:1], 480), [[479.0, 0.0]])


def test_manifest_orientation_from_metadata(tmp_path):
    release = write_capture(tmp_path / "release", write_metadata=False, with_mps=False, with_colmap=False)
    assert read_manifest(release.root).aria_orientation == "upright"  # a release sequence
    ours = write_capture(tmp_path / "ours", with_mps=False, with_colmap=False)
    assert read_manifest(ours.root).aria_orientation == "sensor"  # our metadata.json, no key
    meta_path = ours.root / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "aria_orientation": "upright"}))
    assert read_manifest(ours.root).aria_orientation == "upright"
    meta_path.write_text(json.dumps({**meta, "aria_orientation": "sideways"}))
    with pytest.raises(CaptureFormatError, match="aria_orientation is 'sideways'") as info:
        read_manifest(ours.root)
    assert str(meta_path) in str(info.value)


def test_vio_of_an_upright_capture_gives_the_stored_image_cameras(tmp_path):
    """The camera-pose solver's per-device input (calib files) follows the declared orientation:
    the same calib files read as upright give the upright lens and the turned camera frame."""
    cap = write_capture(tmp_path / "clip", with_mps=False, with_colmap=False, slam_size=(64, 48))
    sensor_manifest = read_manifest(cap.root)
    meta_path = cap.root / "metadata.json"
    meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), "aria_orientation": "upright"}))
    upright_manifest = read_manifest(cap.root)
    sensor = read_ego_device(cap.root, sensor_manifest, "aria01", "calib", 1000)
    upright = read_ego_device(cap.root, upright_manifest, "aria01", "calib", 1000)
    # A point 2 m in front of the left camera, off axis; its upright pixel is the turned sensor pixel.
    T = sensor.T_vio_cam["left"][0]
    p = T[:3, :3] @ [0.3, -0.2, 2.0] + T[:3, 3]
    def pixel(device):
        Tw = device.T_vio_cam["left"][0]
        p_cam = Tw[:3, :3].T @ (p - Tw[:3, 3])
        return device.lenses["left"][0].camera().project(p_cam)
    # Read as upright, the 64-wide stored image is the 48 x 64 sensor image turned: sensor height 64.
    np.testing.assert_allclose(pixel(upright), sensor_to_upright_pixels(pixel(sensor), 64), atol=1e-9)
    np.testing.assert_allclose(upright.T_vio_cam["left"][0][:3, 3], T[:3, 3])  # same centre
    assert not np.allclose(pixel(upright), pixel(sensor), atol=1.0)
