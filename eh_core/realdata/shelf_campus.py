"""Shelf and Campus (Belagiannis et al., CVPR 2014) as mmpose ships them (``tests/data/shelf``).

Files in the folder: ``calibration_{shelf,campus}.json`` (per camera ``R``, ``T`` = camera centre
in millimetres, ``fx fy cx cy``, ``k`` (3), ``p`` (2); ``x_cam = R @ (X - T)``), ``actorsGT.mat``
(``actor3D`` metres, ``actor2D`` pixels, empty where an actor is not annotated) and, for Shelf,
``pred_shelf_maskrcnn_hrnet_coco.pkl`` (HRNet COCO-17 predictions keyed ``"<camera>_<frame>"``).
"""

from __future__ import annotations

import dataclasses
import json
import pickle
from pathlib import Path

import numpy as np
import scipy.io

from eh_core.cameras import OpenCVCamera, PosedCamera
from eh_core.capture.errors import CaptureFormatError

NUM_JOINTS = 14
SHELF_IMAGE_SIZE = (1032, 776)  # (width, height)
CAMPUS_IMAGE_SIZE = (360, 288)


@dataclasses.dataclass(frozen=True)
class ShelfCampusData:
    """One dataset excerpt (C cameras, A actors, F frames, 14 Shelf joints).

    cameras     C PosedCameras, world in metres
    actor3d     (A, F, 14, 3) metres, NaN where the actor is not annotated
    actor2d     (C, A, F, 14, 2) pixels, NaN where not annotated
    hrnet       (camera, frame) -> (P, 17, 3) HRNet COCO-17 ``x, y, score`` ({} when absent)
    image_size  (width, height)
    """

    name: str
    cameras: list
    actor3d: np.ndarray
    actor2d: np.ndarray
    hrnet: dict
    image_size: tuple


def load_shelf(root: Path) -> ShelfCampusData:
    """Shelf from ``root`` (e.g. ``realdata/shelf_mmpose``)."""
    return _load(Path(root), "shelf", SHELF_IMAGE_SIZE, "pred_shelf_maskrcnn_hrnet_coco.pkl")


def load_campus(root: Path) -> ShelfCampusData:
    """Campus from ``root`` (e.g. ``realdata/campus_mmpose``)."""
    return _load(Path(root), "campus", CAMPUS_IMAGE_SIZE, "pred_campus_maskrcnn_hrnet_coco.pkl")


def _load(root: Path, name: str, image_size: tuple[int, int], hrnet_file: str) -> ShelfCampusData:
    cameras = _load_cameras(root / f"calibration_{name}.json", image_size)
    actor3d, actor2d = _load_actors(root / "actorsGT.mat", len(cameras))
    hrnet_path = root / hrnet_file
    hrnet = _load_hrnet(hrnet_path) if hrnet_path.is_file() else {}
    return ShelfCampusData(name, cameras, actor3d, actor2d, hrnet, image_size)


def _load_cameras(path: Path, image_size: tuple[int, int]) -> list[PosedCamera]:
    try:
        calib = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise CaptureFormatError(path, f"cannot read calibration: {err}") from err
    cameras = []
    for key in sorted(calib, key=int):
        c = calib[key]
        try:
            R = np.asarray(c["R"], dtype=np.float64)
            centre_m = np.asarray(c["T"], dtype=np.float64).reshape(3) / 1000.0
            K = np.array([[c["fx"], 0.0, c["cx"]], [0.0, c["fy"], c["cy"]], [0.0, 0.0, 1.0]])
            k = np.asarray(c["k"], dtype=np.float64).reshape(3)
            p = np.asarray(c["p"], dtype=np.float64).reshape(2)
            # mmpose's p[0], p[1] are OpenCV's p1, p2 (p[0] multiplies 2xy in x, r^2 + 2y^2 in y).
            model = OpenCVCamera(K, (k[0], k[1], p[0], p[1], k[2]), *image_size)
            cameras.append(PosedCamera.from_world_to_camera(model, R, -R @ centre_m))
        except (KeyError, TypeError, ValueError) as err:
            raise CaptureFormatError(path, f"camera {key!r}: {err}") from err
    if not cameras:
        raise CaptureFormatError(path, "no cameras")
    return cameras


def _load_actors(path: Path, num_cameras: int) -> tuple[np.ndarray, np.ndarray]:
    try:
        mat = scipy.io.loadmat(path)
        cells3d, cells2d = mat["actor3D"], mat["actor2D"]
    except (OSError, ValueError, KeyError) as err:
        raise CaptureFormatError(path, f"cannot read actor3D / actor2D: {err}") from err
    num_actors = cells3d.shape[1]
    num_frames = cells3d[0, 0].shape[0]
    actor3d = np.full((num_actors, num_frames, NUM_JOINTS, 3), np.nan)
    actor2d = np.full((num_cameras, num_actors, num_frames, NUM_JOINTS, 2), np.nan)
    for a in range(num_actors):
        for f in range(num_frames):
            joints = cells3d[0, a][f, 0]
            if joints.size == 0:
                continue
            if joints.shape != (NUM_JOINTS, 3):
                raise CaptureFormatError(path, f"actor3D[{a}][{f}] has shape {joints.shape}, expected (14, 3)")
            actor3d[a, f] = joints
            views = cells2d[0, a][f, 0]
            if views.shape[1] != num_cameras:
                raise CaptureFormatError(
                    path, f"actor2D[{a}][{f}] has {views.shape[1]} views, the calibration has {num_cameras}"
                )
            for c in range(num_cameras):
                if views[0, c].size:
                    actor2d[c, a, f] = views[0, c]
    return actor3d, actor2d


def _load_hrnet(path: Path) -> dict[tuple[int, int], np.ndarray]:
    # The pickle holds only builtins and numpy arrays (a defaultdict of lists of {"pred": array}).
    try:
        with path.open("rb") as fh:
            raw = pickle.load(fh)
        out = {}
        for key, people in raw.items():
            camera, frame = (int(v) for v in key.split("_"))
            preds = [np.asarray(person["pred"], dtype=np.float64) for person in people]
            out[camera, frame] = np.stack(preds) if preds else np.zeros((0, 17, 3))
    except (OSError, pickle.UnpicklingError, ValueError, KeyError, AttributeError) as err:
        raise CaptureFormatError(path, f"cannot read HRNet predictions: {err}") from err
    for key, value in out.items():
        if value.shape[1:] != (17, 3):
            raise CaptureFormatError(path, f"predictions {key} have shape {value.shape}, expected (P, 17, 3)")
    return out
