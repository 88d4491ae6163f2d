"""Read VIO: each Aria device's camera poses in its own VIO world (metric, z up) and its lenses,
at the clip's frames, from the per-frame calib files or from MPS output."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eh_core.calibration.settings import CameraPosesError
from eh_core.cameras import AriaFisheye624Camera
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.cameras.orientation import upright_params, upright_T_world_cam
from eh_core.cameras.transforms import invert_rigid
from eh_core.capture import (
    STREAMS,
    ClipManifest,
    online_calibration_cameras,
    read_aria_calibs,
    read_mps_online_calibration,
    read_mps_trajectory,
)
from eh_core.capture.mps import MPS_CAMERA_LABELS


@dataclasses.dataclass(frozen=True)
class EgoDevice:
    """One device's VIO at the clip's frames: ``frames`` (T,), per stream (``rgb``, ``left``,
    ``right``) ``T_vio_cam`` (T, 4, 4) and one lens per frame."""

    device: str
    frames: np.ndarray
    T_vio_cam: dict
    lenses: dict  # stream -> list of ColmapLens (params padded to 16), one per frame

    def subset(self, rows) -> "EgoDevice":
        """The same device at the frames of ``rows`` (indices into ``frames``, ascending)."""
        rows = np.asarray(rows, dtype=np.int64)
        return EgoDevice(self.device, self.frames[rows], {s: T[rows] for s, T in self.T_vio_cam.items()},
                         {s: [lenses[i] for i in rows] for s, lenses in self.lenses.items()})


def view_row(manifest: ClipManifest, view: str) -> int:
    """Row of ``view`` in the manifest's per-view columns."""
    return int(np.flatnonzero(np.asarray(manifest.view) == view)[0])


def read_ego_device(root: Path, manifest: ClipManifest, device: str, vio_source: str,
                    tolerance_us: int) -> EgoDevice:
    """VIO poses of every stream of ``device`` at the manifest's frames, from calib or MPS."""
    frames = np.asarray(manifest.frames, dtype=np.int64)
    sizes = {s: (int(manifest.width[view_row(manifest, f"{device}/{s}")]),
                 int(manifest.height[view_row(manifest, f"{device}/{s}")])) for s in STREAMS}
    use_mps = uses_mps(manifest, device, vio_source)
    if use_mps:
        mps_dir = root / "ego" / device / "mps"
        trajectory = read_mps_trajectory(mps_dir / "closed_loop_trajectory.csv")
        records = read_mps_online_calibration(mps_dir / "online_calibration.jsonl")
        # Tracking time 0 is the first frame (docs/capture-format.md); nearest pose, within tolerance.
        wanted = np.round(np.asarray(manifest.timestamps_s) * 1e6).astype(np.int64)
        T_vio_device = trajectory.T_world_device[_nearest(trajectory.timestamps_us, wanted, tolerance_us,
                                                          mps_dir / "closed_loop_trajectory.csv")]
        record_times = np.array([r["tracking_timestamp_us"] for r in records], dtype=np.int64)
        record_index = _nearest(record_times, wanted, None, mps_dir / "online_calibration.jsonl")
        T_vio_cam, lenses = {}, {}
        for stream in STREAMS:
            label = MPS_CAMERA_LABELS[stream]
            cams = [online_calibration_cameras(records[k]).get(label) for k in record_index]
            if any(c is None for c in cams):
                raise CameraPosesError(f"{mps_dir / 'online_calibration.jsonl'}: no {label!r} camera record")
            T_vio_cam[stream] = T_vio_device @ np.stack([c.T_device_camera for c in cams])
            lenses[stream] = np.stack([c.params for c in cams])
        return _stored_orientation(manifest, EgoDevice(device, frames, T_vio_cam, lenses), sizes)
    series = read_aria_calibs(root / "ego" / device)
    index = {int(f): i for i, f in enumerate(series.frames)}
    missing = [int(f) for f in frames if int(f) not in index]
    if missing:
        raise CameraPosesError(f"{root / 'ego' / device / 'calib'}: no calibration for frames {missing[:5]}")
    rows = np.array([index[int(f)] for f in frames])
    T_vio_cam = {s: invert_rigid(series.T_cam_world[s][rows]) for s in STREAMS}
    params = {s: series.intrinsics[s][rows] for s in STREAMS}
    return _stored_orientation(manifest, EgoDevice(device, frames, T_vio_cam, params), sizes)


def _stored_orientation(manifest: ClipManifest, sensor: EgoDevice, sizes: dict) -> EgoDevice:
    """The device's cameras for its stored images: calib and MPS files give the sensor lens and
    pose (``lenses``: stream -> (T, 15) params); an upright capture (the release) turns both to
    the upright images (``eh_core.cameras.orientation``). Lenses become ColmapLens lists."""
    T_vio_cam, lenses = dict(sensor.T_vio_cam), {}
    for s in STREAMS:
        params = np.asarray(sensor.lenses[s], dtype=np.float64)
        if manifest.aria_orientation == "upright":
            params = upright_params(params, sizes[s][0])
            T_vio_cam[s] = upright_T_world_cam(T_vio_cam[s])
        lenses[s] = _lenses(params, sizes[s], AriaFisheye624Camera)
    return EgoDevice(sensor.device, sensor.frames, T_vio_cam, lenses)


def uses_mps(manifest: ClipManifest, device: str, vio_source: str) -> bool:
    """Whether ``device``'s VIO is read from MPS output (else from the per-frame calib files)."""
    return vio_source == "mps" or (vio_source == "auto" and device in manifest.has_mps)


def _lenses(params_per_frame, size, camera_class) -> list:
    """One ColmapLens per frame; identical parameter rows share one conversion."""
    cache, out = {}, []
    for params in params_per_frame:
        key = tuple(np.asarray(params, dtype=np.float64).tolist())
        if key not in cache:
            cache[key] = ColmapLens.from_camera(camera_class(np.asarray(key), *size))
        out.append(cache[key])
    return out


def _nearest(times: np.ndarray, wanted: np.ndarray, tolerance: int | None, path: Path) -> np.ndarray:
    """Index of the nearest of ascending ``times`` for each ``wanted``; error past ``tolerance``."""
    times = np.asarray(times, dtype=np.int64)
    right = np.clip(np.searchsorted(times, wanted), 1, len(times) - 1) if len(times) > 1 else np.zeros(len(wanted), int)
    left = np.maximum(right - 1, 0)
    pick = np.where(np.abs(times[left] - wanted) <= np.abs(times[right] - wanted), left, right)
    if tolerance is not None:
        gap = np.abs(times[pick] - wanted)
        if np.any(gap > tolerance):
            k = int(np.argmax(gap))
            raise CameraPosesError(
                f"{path}: no pose within {tolerance} us of frame time {int(wanted[k])} us (nearest {int(times[pick[k]])} us)"
            )
    return pick
