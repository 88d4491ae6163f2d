"""Writing a synthetic capture in the EgoHumans layout (docs/capture-format.md).

Text formats go through the capture reader's own writers (``write_aria_calib``,
``write_mps_trajectory``, ``write_mps_online_calibration``), so the reader reads exactly what
the simulator writes. Everything is written into a hidden sibling folder first and moved into
place at the end (:func:`staged_capture`), so an interrupted run leaves no half capture.
Bytes depend only on the inputs: JPEGs from cv2.imencode (deterministic libjpeg), JSON with
sorted keys, Parquet without timestamps.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from eh_core.capture import (
    MPS_CAMERA_LABELS,
    STREAMS,
    AriaFrameCalib,
    AriaStreamCalib,
    make_camera_record,
    make_online_calibration_record,
    write_aria_calib,
    write_mps_online_calibration,
    write_mps_trajectory,
)
from eh_core.capture._textio import atomic_write_text
from eh_core.cameras import CameraModel
from eh_core.cameras.readers import camera_to_colmap
from eh_core.cameras.transforms import invert_rigid
from eh_core.synth.rig import AriaRig


def frame_name(frame: int) -> str:
    return f"{frame:05d}"


def exo_image_path(root: Path, camera: str, frame: int) -> Path:
    return root / "exo" / camera / "images" / f"{frame_name(frame)}.jpg"


def ego_image_path(root: Path, device: str, stream: str, frame: int) -> Path:
    return root / "ego" / device / "images" / stream / f"{frame_name(frame)}.jpg"


def write_jpeg(path: Path, image: np.ndarray, quality: int) -> int:
    """Write an (H, W, 3) RGB or (H, W) grey uint8 image as JPEG; returns the byte count."""
    array = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    ok, data = cv2.imencode(".jpg", array, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError(f"{path}: JPEG encoding failed")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.tobytes())
    return len(data)


def write_json(path: Path, payload: dict) -> Path:
    """Pretty, key-sorted JSON (byte-stable), atomic."""
    return atomic_write_text(path, json.dumps(payload, indent=1, sort_keys=True, allow_nan=False) + "\n")


def write_exo_intrinsics(root: Path, camera: str, model: CameraModel) -> Path:
    """``exo/camNN/intrinsics.json``: COLMAP model name, parameter order and pixel convention."""
    name, params = camera_to_colmap(model)
    return write_json(
        root / "exo" / camera / "intrinsics.json",
        {"model": name, "width": model.width, "height": model.height, "params": params},
    )


def write_aria_device(
    root: Path,
    rig: AriaRig,
    frames: list[int],
    timestamps_us: np.ndarray,
    T_vio_device: np.ndarray,
    mps: bool = True,
) -> None:
    """Per-frame calib files, MPS trajectory and online calibration of one device (``mps``
    False: calib files only, as in the release).

    T_vio_device  (T, 4, 4) the simulated VIO poses (device -> this device's VIO world)
    The calibrations are those of the written images (the preset resolution).
    """
    device_dir = root / "ego" / rig.device
    for i, frame in enumerate(frames):
        streams = {}
        for stream in STREAMS:
            T_cam_vio = invert_rigid(T_vio_device[i] @ rig.T_device_cam[stream])
            streams[stream] = AriaStreamCalib(rig.models[stream].params.copy(), T_cam_vio)
        write_aria_calib(
            device_dir / "calib" / f"{frame_name(frame)}.txt",
            AriaFrameCalib(**streams, device=rig.device),
        )
    if not mps:
        return
    mps = device_dir / "mps"
    write_mps_trajectory(mps / "closed_loop_trajectory.csv", timestamps_us, T_vio_device)
    cameras = [
        make_camera_record(MPS_CAMERA_LABELS[s], rig.models[s].params, rig.T_device_cam[s])
        for s in ("left", "right", "rgb")  # the order of the real MPS files
    ]
    records = [make_online_calibration_record(int(t), cameras) for t in timestamps_us]
    write_mps_online_calibration(mps / "online_calibration.jsonl", records)


@contextlib.contextmanager
def staged_capture(out_dir: Path) -> Iterator[Path]:
    """Yield a fresh hidden folder next to ``out_dir``; on success it replaces ``out_dir``.

    On an exception the staging folder is removed and ``out_dir`` is left as it was.
    """
    out_dir = Path(out_dir).absolute()
    if out_dir.exists() and not out_dir.is_dir():
        raise FileExistsError(f"{out_dir}: exists and is not a folder")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent))
    stage.chmod(0o755)  # mkdtemp makes it private; the capture is an ordinary folder
    try:
        yield stage
        _normalise_permissions(stage)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if out_dir.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".old", dir=out_dir.parent))
        os.replace(out_dir, old / "capture")
    os.replace(stage, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _normalise_permissions(root: Path) -> None:
    """Folders 0755 and files 0644: atomic writers create private temp files (mkstemp)."""
    for folder, dirs, files in os.walk(root):
        for name in dirs:
            os.chmod(os.path.join(folder, name), 0o755)
        for name in files:
            os.chmod(os.path.join(folder, name), 0o644)
