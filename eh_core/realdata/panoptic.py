"""CMU Panoptic Studio excerpt as mmpose ships it (``tests/data/panoptic_body3d/<sequence>``).

``calibration_<sequence>.json``: per camera ``K``, ``distCoef`` (OpenCV k1, k2, p1, p2, k3),
``R``, ``t`` (centimetres), ``x_cam = R @ X + t``. ``hdPose3d_stage1_coco19/body3DScene_<frame>.json``:
``bodies[i].joints19`` = 19 x (x, y, z, conf) in centimetres. Everything is returned in metres,
in Panoptic's own world frame (not z-up).
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np

from eh_core.cameras import OpenCVCamera, PosedCamera
from eh_core.capture.errors import CaptureFormatError

NUM_JOINTS = 19
CM = 0.01


@dataclasses.dataclass(frozen=True)
class PanopticData:
    """C cameras of one type, F frames, P bodies (padded), 19 Panoptic joints.

    camera_names  C names (``"00_00"``, ...)
    cameras       C PosedCameras, metres
    frames        F frame numbers (from ``body3DScene_<frame>.json``)
    body_ids      (F, P) int, -1 where padded
    joints        (F, P, 19, 3) metres, NaN where padded
    confidence    (F, P, 19) Panoptic's confidence (-1 where it did not reconstruct the joint),
                  0 where padded
    """

    camera_names: list
    cameras: list
    frames: list
    body_ids: np.ndarray
    joints: np.ndarray
    confidence: np.ndarray


def load_panoptic(root: Path, camera_type: str = "hd") -> PanopticData:
    """A Panoptic sequence folder (e.g. ``realdata/panoptic/160906_band1``); ``camera_type`` is
    ``"hd"`` (1920x1080), ``"vga"`` or ``"kinect"``."""
    root = Path(root)
    calib_files = sorted(root.glob("calibration_*.json"))
    if len(calib_files) != 1:
        raise CaptureFormatError(root, f"expected one calibration_*.json, found {len(calib_files)}")
    names, cameras = _load_cameras(calib_files[0], camera_type)
    frames, ids, joints, conf = _load_bodies(root / "hdPose3d_stage1_coco19")
    return PanopticData(names, cameras, frames, ids, joints, conf)


def _load_cameras(path: Path, camera_type: str) -> tuple[list[str], list[PosedCamera]]:
    try:
        entries = json.loads(path.read_text())["cameras"]
    except (OSError, json.JSONDecodeError, KeyError) as err:
        raise CaptureFormatError(path, f"cannot read cameras: {err}") from err
    names, cameras = [], []
    for entry in sorted((e for e in entries if e.get("type") == camera_type), key=lambda e: e["name"]):
        try:
            width, height = entry["resolution"]
            model = OpenCVCamera(entry["K"], entry["distCoef"], width, height)
            t = np.asarray(entry["t"], dtype=np.float64).reshape(3) * CM
            cameras.append(PosedCamera.from_world_to_camera(model, entry["R"], t))
        except (KeyError, TypeError, ValueError) as err:
            raise CaptureFormatError(path, f"camera {entry.get('name')!r}: {err}") from err
        names.append(entry["name"])
    if not cameras:
        raise CaptureFormatError(path, f"no cameras of type {camera_type!r}")
    return names, cameras


def _load_bodies(folder: Path):
    files = sorted(folder.glob("body3DScene_*.json"))
    if not files:
        raise CaptureFormatError(folder, "no body3DScene_*.json files")
    frames, per_frame = [], []
    for path in files:
        match = re.fullmatch(r"body3DScene_(\d+)\.json", path.name)
        if match is None:
            raise CaptureFormatError(path, "file name is not body3DScene_<frame>.json")
        try:
            bodies = json.loads(path.read_text())["bodies"]
            parsed = [
                (int(b["id"]), np.asarray(b["joints19"], dtype=np.float64).reshape(NUM_JOINTS, 4)) for b in bodies
            ]
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise CaptureFormatError(path, f"bad bodies / joints19 (19 x 4 values each): {err}") from err
        frames.append(int(match.group(1)))
        per_frame.append(parsed)
    num_bodies = max((len(p) for p in per_frame), default=0)
    ids = np.full((len(files), num_bodies), -1, dtype=np.int64)
    joints = np.full((len(files), num_bodies, NUM_JOINTS, 3), np.nan)
    conf = np.zeros((len(files), num_bodies, NUM_JOINTS))
    for f, parsed in enumerate(per_frame):
        for p, (body_id, values) in enumerate(parsed):
            ids[f, p] = body_id
            joints[f, p] = values[:, :3] * CM
            conf[f, p] = values[:, 3]
    return frames, ids, joints, conf
