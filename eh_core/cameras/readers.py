"""Camera models from Aria calibrations (MPS online calibration, EgoHumans calib lines) and COLMAP.

COLMAP puts the centre of the top-left pixel at (0.5, 0.5) (its SIFT keypoints carry that
offset); this project puts it at (0, 0) (OpenCV, Aria). ``camera_from_colmap`` therefore
subtracts 0.5 from COLMAP's principal point and ``camera_to_colmap`` adds it back; focal lengths
and distortion are the same in both. Anyone handing pixel coordinates to pycolmap directly must
add 0.5 the same way.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.cameras.base import CameraModel
from eh_core.cameras.fisheye624 import AriaFisheye624Camera
from eh_core.cameras.models import OpenCVCamera, OpenCVFisheyeCamera, PinholeCamera
from eh_core.cameras.posed import PosedCamera

ARIA_PROJECTION_NAME = "FisheyeRadTanThinPrism"
# Aria (gen 1) full-resolution sensor sizes by calibration label; the jsonl does not store them.
ARIA_IMAGE_SIZES = {
    "camera-slam-left": (640, 480),
    "camera-slam-right": (640, 480),
    "camera-rgb": (2880, 2880),
}
COLMAP_PIXEL_OFFSET = 0.5  # COLMAP pixel centre (0.5, 0.5) vs this project's (0, 0)


class CalibrationError(ValueError):
    """A calibration record or parameter list is malformed; the message says which and why."""


# ---------------------------------------------------------------------- Aria
def _pose_from_translation_quaternion(block: dict, what: str) -> np.ndarray:
    """``{"Translation": [x, y, z], "UnitQuaternion": [w, [x, y, z]]}`` -> 4x4 (Hamilton quaternion)."""
    try:
        translation = np.asarray(block["Translation"], dtype=np.float64)
        w, xyz = block["UnitQuaternion"]
        quat = np.array([*np.asarray(xyz, dtype=np.float64), float(w)])  # scipy wants (x, y, z, w)
    except (KeyError, TypeError, ValueError) as err:
        raise CalibrationError(
            f"{what}: expected {{'Translation': [x, y, z], 'UnitQuaternion': [w, [x, y, z]]}}, got {block!r}"
        ) from err
    if translation.shape != (3,) or quat.shape != (4,) or not np.all(np.isfinite(np.r_[translation, quat])):
        raise CalibrationError(f"{what}: bad translation {translation.tolist()} or quaternion {quat.tolist()}")
    if abs(np.linalg.norm(quat) - 1.0) > 1e-6:
        raise CalibrationError(f"{what}: quaternion is not unit (norm {np.linalg.norm(quat):.9f})")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = translation
    return T


def aria_camera_from_online_calibration(
    camera_record: dict, *, image_size: tuple[int, int] | None = None
) -> tuple[AriaFisheye624Camera, np.ndarray]:
    """One entry of ``CameraCalibrations`` of an MPS ``online_calibration.jsonl`` line ->
    ``(model, T_device_camera)`` (4x4, camera -> device, metres).

    ``image_size`` (width, height) defaults to the full sensor size of the camera's ``Label``
    (``ARIA_IMAGE_SIZES``).
    """
    label = camera_record.get("Label", "?") if isinstance(camera_record, dict) else "?"
    what = f"Aria camera calibration {label!r}"
    if not isinstance(camera_record, dict):
        raise CalibrationError(f"{what}: expected a dict, got {type(camera_record).__name__}")
    projection = camera_record.get("Projection")
    if not isinstance(projection, dict) or "Params" not in projection:
        raise CalibrationError(f"{what}: no 'Projection': {{'Name', 'Params'}} block")
    if projection.get("Name") != ARIA_PROJECTION_NAME:
        raise CalibrationError(
            f"{what}: projection model {projection.get('Name')!r} is not supported (only {ARIA_PROJECTION_NAME!r})"
        )
    params = np.asarray(projection["Params"], dtype=np.float64).reshape(-1)
    if params.size != 15:
        raise CalibrationError(f"{what}: {ARIA_PROJECTION_NAME} needs 15 params, got {params.size}")
    if image_size is None:
        if label not in ARIA_IMAGE_SIZES:
            raise CalibrationError(
                f"{what}: unknown label, pass image_size= (known: {sorted(ARIA_IMAGE_SIZES)})"
            )
        image_size = ARIA_IMAGE_SIZES[label]
    if "T_Device_Camera" not in camera_record:
        raise CalibrationError(f"{what}: no 'T_Device_Camera'")
    T_device_camera = _pose_from_translation_quaternion(camera_record["T_Device_Camera"], f"{what} T_Device_Camera")
    try:
        model = AriaFisheye624Camera(params, *image_size)
    except ValueError as err:
        raise CalibrationError(f"{what}: {err}") from err
    return model, T_device_camera


def aria_cameras_from_online_calibration(record: dict) -> dict[str, tuple[AriaFisheye624Camera, np.ndarray]]:
    """One ``online_calibration.jsonl`` line (parsed) -> ``{label: (model, T_device_camera)}``
    for every camera with the FisheyeRadTanThinPrism model (others, e.g. eye tracking, are skipped)."""
    cameras = record.get("CameraCalibrations") if isinstance(record, dict) else None
    if not isinstance(cameras, list) or not cameras:
        raise CalibrationError("Aria online calibration: no 'CameraCalibrations' list in the record")
    out = {}
    for camera in cameras:
        if (camera.get("Projection") or {}).get("Name") != ARIA_PROJECTION_NAME:
            continue
        out[camera.get("Label", f"camera{len(out)}")] = aria_camera_from_online_calibration(camera)
    if not out:
        raise CalibrationError(f"Aria online calibration: no {ARIA_PROJECTION_NAME} camera in the record")
    return out


def aria_camera_from_calib_lines(
    intrinsics: Sequence[float], extrinsics: Sequence[float], width: int, height: int
) -> PosedCamera:
    """EgoHumans ``ego/ariaNN/calib/%05d.txt`` lines -> PosedCamera.

    ``intrinsics``: 15 Fisheye624 values; ``extrinsics``: 12 values, the 3x4 ``[R | t]`` of
    ``T_cam_world`` (world -> camera, metres) stored **column-major**, as the EgoHumans release
    writes it and its official reader parses it (``reshape(4, 3).T``).
    """
    k = np.asarray(intrinsics, dtype=np.float64).reshape(-1)
    e = np.asarray(extrinsics, dtype=np.float64).reshape(-1)
    if k.size != 15:
        raise CalibrationError(f"Aria calib intrinsics: expected 15 values, got {k.size}")
    if e.size != 12:
        raise CalibrationError(f"Aria calib extrinsics: expected 12 values (3x4 [R|t]), got {e.size}")
    T = np.eye(4)
    T[:3, :] = e.reshape(4, 3).T  # column-major, as the release stores it
    try:
        return PosedCamera(AriaFisheye624Camera(k, width, height), T)
    except ValueError as err:
        raise CalibrationError(f"Aria calib lines: {err}") from err


# ---------------------------------------------------------------------- COLMAP
def _K(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


# name -> (number of params, number of focal lengths (= index of cx), builder from params in
# this project's pixel convention, width, height)
_COLMAP_MODELS = {
    "SIMPLE_PINHOLE": (3, 1, lambda p, w, h: PinholeCamera(_K(p[0], p[0], p[1], p[2]), w, h)),
    "PINHOLE": (4, 2, lambda p, w, h: PinholeCamera(_K(*p[:4]), w, h)),
    "SIMPLE_RADIAL": (4, 1, lambda p, w, h: OpenCVCamera(_K(p[0], p[0], p[1], p[2]), (p[3], 0, 0, 0), w, h)),
    "RADIAL": (5, 1, lambda p, w, h: OpenCVCamera(_K(p[0], p[0], p[1], p[2]), (p[3], p[4], 0, 0), w, h)),
    "OPENCV": (8, 2, lambda p, w, h: OpenCVCamera(_K(*p[:4]), p[4:8], w, h)),
    "FULL_OPENCV": (12, 2, lambda p, w, h: OpenCVCamera(_K(*p[:4]), p[4:12], w, h)),
    "OPENCV_FISHEYE": (8, 2, lambda p, w, h: OpenCVFisheyeCamera(_K(*p[:4]), p[4:8], w, h)),
    "SIMPLE_RADIAL_FISHEYE": (
        4, 1, lambda p, w, h: OpenCVFisheyeCamera(_K(p[0], p[0], p[1], p[2]), (p[3], 0, 0, 0), w, h)),
    "RADIAL_FISHEYE": (
        5, 1, lambda p, w, h: OpenCVFisheyeCamera(_K(p[0], p[0], p[1], p[2]), (p[3], p[4], 0, 0), w, h)),
    "RAD_TAN_THIN_PRISM_FISHEYE": (16, 2, lambda p, w, h: _aria_from_colmap(p, w, h)),
}


def _aria_from_colmap(p: np.ndarray, w: int, h: int) -> AriaFisheye624Camera:
    if p[0] != p[1]:
        raise CalibrationError(
            f"COLMAP RAD_TAN_THIN_PRISM_FISHEYE: fx={p[0]} != fy={p[1]}; Aria's model has one focal length"
        )
    return AriaFisheye624Camera(np.concatenate([[p[0]], p[2:]]), w, h)


def camera_from_colmap(model_name: str, width: int, height: int, params: Sequence[float]) -> CameraModel:
    """A COLMAP camera (``cameras.txt`` line / pycolmap ``Camera``) -> camera model.

    Supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV,
    OPENCV_FISHEYE, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE, RAD_TAN_THIN_PRISM_FISHEYE (fx = fy).
    The principal point is moved from COLMAP's pixel convention to this project's (-0.5).
    """
    name = str(model_name).upper()
    if name not in _COLMAP_MODELS:
        raise CalibrationError(
            f"COLMAP camera model {model_name!r} is not supported (supported: {sorted(_COLMAP_MODELS)})"
        )
    count, cx, build = _COLMAP_MODELS[name]
    p = np.asarray(params, dtype=np.float64).reshape(-1).copy()
    if p.size != count:
        raise CalibrationError(f"COLMAP {name}: expected {count} params, got {p.size}: {p.tolist()}")
    if not np.all(np.isfinite(p)):
        raise CalibrationError(f"COLMAP {name}: non-finite params {p.tolist()}")
    p[cx : cx + 2] -= COLMAP_PIXEL_OFFSET
    try:
        return build(p, int(width), int(height))
    except CalibrationError:
        raise
    except ValueError as err:
        raise CalibrationError(f"COLMAP {name}: {err}") from err


def camera_to_colmap(model: CameraModel) -> tuple[str, list[float]]:
    """Camera model -> ``(COLMAP model name, params)`` in COLMAP's order and pixel convention
    (+0.5 on the principal point); ``camera_from_colmap(name, model.width, model.height, params)``
    gives the model back."""
    if isinstance(model, PinholeCamera):
        K = model.K
        name, p = "PINHOLE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    elif isinstance(model, OpenCVCamera):
        K, d = model.K, np.zeros(8)
        d[: model.dist.size] = model.dist
        if np.any(d[4:] != 0):
            name, p = "FULL_OPENCV", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d]
        else:
            name, p = "OPENCV", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d[:4]]
    elif isinstance(model, OpenCVFisheyeCamera):
        K = model.K
        name, p = "OPENCV_FISHEYE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *model.dist]
    elif isinstance(model, AriaFisheye624Camera):
        q = model.params
        name, p = "RAD_TAN_THIN_PRISM_FISHEYE", [q[0], q[0], q[1], q[2], *q[3:]]
    else:
        raise CalibrationError(f"camera_to_colmap: no COLMAP model for {type(model).__name__}")
    p = [float(v) for v in p]
    cx = _COLMAP_MODELS[name][1]
    p[cx] += COLMAP_PIXEL_OFFSET
    p[cx + 1] += COLMAP_PIXEL_OFFSET
    return name, p
