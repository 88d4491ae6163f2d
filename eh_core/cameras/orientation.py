"""Aria image orientation: the sensor image and the upright image of the EgoHumans release.

The release stores Aria images upright for a human; its calib files (``ego/ariaNN/calib``) hold
the lens of the **sensor** image, which is the stored image turned 90 degrees counter-clockwise
(official ``egohumans/lib/datasets/aria_camera.py``, ``AriaCamera``: ``rotated_image_*`` and
``get_aria_location``). The stored (upright) image is therefore the sensor image turned 90
degrees clockwise (``cv2.ROTATE_90_CLOCKWISE``): a sensor pixel ``(xs, ys)`` of an image
``Ws x Hs`` lands at ``(Hs - 1 - ys, xs)`` of the ``Hs x Ws`` upright image (pixel centres at
integers; the official code writes ``Hs - ys``, i.e. pixel edges at integers).

That rotation is exact in the Fisheye624 model: the upright camera is the sensor camera turned
about its optical axis (``x_up = -y_s``, ``y_up = x_s``) with the parameters
``cu' = Hs - 1 - cv``, ``cv' = cu``, ``p0' = -p1``, ``p1' = p0``, ``s' = (-s2, -s3, s0, s1)``
(``f`` and ``k0..k5`` unchanged; the radial part is symmetric, the tangential and thin-prism
terms swap axes). So an upright capture gets a plain ``AriaFisheye624Camera`` and pose for its
stored images, and every consumer of ego pixels works unchanged.
"""

from __future__ import annotations

import numpy as np

ORIENTATIONS = ("sensor", "upright")

# Rotation sensor camera frame -> upright camera frame (x_up = -y_s, y_up = x_s, z unchanged).
R_UPRIGHT_SENSOR = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
T_UPRIGHT_SENSOR = np.eye(4)
T_UPRIGHT_SENSOR[:3, :3] = R_UPRIGHT_SENSOR
T_UPRIGHT_SENSOR.flags.writeable = False


def check_orientation(orientation: str) -> str:
    if orientation not in ORIENTATIONS:
        raise ValueError(f"Aria image orientation must be one of {ORIENTATIONS}, got {orientation!r}")
    return orientation


def upright_params(params: np.ndarray, upright_width: int) -> np.ndarray:
    """``(..., 15)`` Fisheye624 params of the sensor image -> params of the upright image.

    ``upright_width``: width of the stored upright image (= the sensor image's height)."""
    p = np.asarray(params, dtype=np.float64)
    if p.shape[-1] != 15:
        raise ValueError(f"upright_params: expected (..., 15) Fisheye624 params, got {p.shape}")
    out = p.copy()
    out[..., 1] = (upright_width - 1) - p[..., 2]
    out[..., 2] = p[..., 1]
    out[..., 9], out[..., 10] = -p[..., 10], p[..., 9]
    out[..., 11], out[..., 12], out[..., 13], out[..., 14] = -p[..., 13], -p[..., 14], p[..., 11], p[..., 12]
    return out


def sensor_params(params: np.ndarray, upright_width: int) -> np.ndarray:
    """Inverse of ``upright_params``: ``(..., 15)`` upright-image params -> sensor-image params."""
    p = np.asarray(params, dtype=np.float64)
    out = p.copy()
    out[..., 1] = p[..., 2]
    out[..., 2] = (upright_width - 1) - p[..., 1]
    out[..., 9], out[..., 10] = p[..., 10], -p[..., 9]
    out[..., 11], out[..., 12], out[..., 13], out[..., 14] = p[..., 13], p[..., 14], -p[..., 11], -p[..., 12]
    return out


def upright_T_cam_world(T_cam_world: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` world -> sensor camera  ->  world -> upright camera."""
    return T_UPRIGHT_SENSOR @ np.asarray(T_cam_world, dtype=np.float64)


def upright_T_world_cam(T_world_cam: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` sensor camera -> world  ->  upright camera -> world."""
    return np.asarray(T_world_cam, dtype=np.float64) @ T_UPRIGHT_SENSOR.T


def sensor_to_upright_pixels(uv: np.ndarray, sensor_height: int) -> np.ndarray:
    """``(..., 2)`` sensor-image pixels -> upright-image pixels (``(Hs - 1 - y, x)``)."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([(sensor_height - 1) - uv[..., 1], uv[..., 0]], axis=-1)


def upright_to_sensor_pixels(uv: np.ndarray, sensor_height: int) -> np.ndarray:
    """``(..., 2)`` upright-image pixels -> sensor-image pixels."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([uv[..., 1], (sensor_height - 1) - uv[..., 0]], axis=-1)
