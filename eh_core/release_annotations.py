"""The release's own annotations, ``processed_data/`` (the official layout: the exporter's
``eh_core.exports.processed``, whose knowledge of the array layouts this reader shares):

    bboxes/<camera>/<mode>/%05d.npy     list of {"bbox": (5,) [x1, y1, x2, y2, score], "human_name", ...}
    poses2d/<camera>/rgb/%05d.npy       list of {..., "keypoints": (17, 3) x, y, score}
    poses3d/%05d.npy                    {human_name: (17, 4) x, y, z, valid}
    refine_poses3d/%05d.npy             {human_name: (17, 4)}
    fit_poses3d/%05d.npy                {human_name: (17, 4)}
    smpl/%05d.npy                       {human_name: {"joints", "vertices", ...}}

(official ``egohumans/lib/datasets/ego_exo_scene.py``, ``EgoExoScene``: ``bbox_dir``,
``pose2d_dir``, ``pose3d_dir``, ``refine_pose3d_dir``, ``fit_pose3d_dir``, ``smpl_dir``; the
files are read as it reads them, ``np.load(..., allow_pickle=True)`` then ``.tolist()`` /
``.item()``, here through ``capture.safe_pickle`` so no code runs).

Conventions of the release kept as they are: 2D in the stored image's pixels (the release's ego
images are upright, as its 2D is; a capture storing the sensor orientation gets its ego 2D
turned back with the exporter's rule); 3D in the anchor device's Aria world
(``ANCHOR_EGO_CAMERA``, official ``primary_transform``), metres. ``human_name`` is the device
worn; person ids are the manifest's wearers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.manifest import ClipManifest
from eh_core.capture.safe_pickle import load_npy
from eh_core.products import Product

PROCESSED_DIR = "processed_data"
KINDS_2D = ("bboxes", "poses2d")
KINDS_3D = ("poses3d", "refine_poses3d", "fit_poses3d", "smpl")
KINDS = KINDS_2D + KINDS_3D


@dataclasses.dataclass(frozen=True)
class ReleaseAnnotations(Product):
    """One row per (kind, view, frame, person) of the release's ``processed_data``.

    Columns (N rows):
        kind      (N,) str       ``bboxes`` | ``poses2d`` | ``poses3d`` | ``refine_poses3d`` |
                                 ``fit_poses3d`` | ``smpl`` (the folder)
        view      (N,) str       ``cam01`` / ``aria01/rgb`` for 2D kinds, "" for 3D
        frame     (N,) int       ``%05d`` of the file
        person    (N,) int       the wearer's person id (manifest ``wearers``)
        box       (N, 4) f8      ``[x1, y1, x2, y2]`` (2D kinds; NaN for 3D)
        points    (N, 17, 4) f8  2D: ``x, y, score, 0`` (poses2d; NaN for bboxes); 3D:
                                 ``x, y, z, valid`` (smpl: its 17 ``joints``, valid 1)
    Attributes:
        anchor    the device whose Aria world the 3D is in;  counts: kind -> rows
        files     kind -> files read;  root: the processed_data folder
    """

    SCHEMA_VERSION = 1

    kind: np.ndarray
    view: np.ndarray
    frame: np.ndarray
    person: np.ndarray
    box: np.ndarray
    points: np.ndarray
    anchor: str
    counts: dict
    files: dict
    root: str

    def rows_of(self, kind: str) -> np.ndarray:
        return np.flatnonzero(np.asarray(self.kind) == kind)


def has_processed_data(capture_dir: str | Path) -> bool:
    """Whether the capture holds any release annotation folder."""
    root = Path(capture_dir) / PROCESSED_DIR
    return root.is_dir() and any((root / k).is_dir() for k in KINDS)


def _upright_to_stored(xy: np.ndarray, manifest: ClipManifest, view: str) -> np.ndarray:
    """Ego 2D of the release (upright) in the stored image's pixels: unchanged for an upright
    capture; turned back with the exporter's rule for one that stores the sensor orientation."""
    if manifest.aria_orientation == "upright" or not view.startswith("aria"):
        return xy
    from eh_core.exports.processed import from_human_frame, human_frame_width

    return from_human_frame(xy, human_frame_width(manifest, view))


def _person(name, path: Path, ids: dict) -> int | None:
    if not isinstance(name, str):
        raise CaptureFormatError(path, f"human_name must be a device name, got {name!r}")
    return ids.get(name)  # an excluded device (INVALID_ARIAS) or a person without glasses: skipped


def _load(path: Path, want: type):
    try:
        array = load_npy(path)
    except Exception as exc:  # truncated, not .npy, foreign classes: the file is bad
        raise CaptureFormatError(path, f"not an official processed_data file: {exc}") from None
    value = array.tolist() if want is list else (array.item() if array.shape == () else None)
    if not isinstance(value, want):
        raise CaptureFormatError(path, f"expected a saved {want.__name__}, got {type(value).__name__}")
    return value


def _array(value, shape: tuple, path: Path, what: str) -> np.ndarray:
    """A numeric array of ``shape`` at least, cut to it: the last axis may be longer (``bbox``
    has a score) and so may the first of a keypoint array (the official 2D model is
    COCO-WholeBody, 133 keypoints, whose first 17 are the COCO-17 body)."""
    try:
        out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CaptureFormatError(path, f"{what} is not numeric") from None
    if out.ndim != len(shape) or any(n < m for n, m in zip(out.shape, shape)):
        raise CaptureFormatError(path, f"{what}: expected shape {shape}, got {out.shape}")
    return out[tuple(slice(0, m) if k < len(shape) - 1 else slice(None) for k, m in enumerate(shape))]


def read_release_annotations(capture_dir: str | Path, manifest: ClipManifest) -> ReleaseAnnotations | None:
    """Every ``processed_data`` file of the clip's views and frames (module docstring); None when
    the capture has none. A missing file for a frame is no annotation (the release has gaps); a
    malformed one is a CaptureFormatError naming it."""
    root = Path(capture_dir) / PROCESSED_DIR
    if not has_processed_data(capture_dir):
        return None
    ids = {str(d): int(p) for d, p in manifest.wearers.items()}
    rows: dict[str, list] = {k: [] for k in ("kind", "view", "frame", "person", "box", "points")}
    files = dict.fromkeys(KINDS, 0)
    nan_points = np.full((17, 4), np.nan)

    def add(kind, view, frame, person, box, points):
        for key, value in zip(rows, (kind, view, frame, person, box, points)):
            rows[key].append(value)

    frames = [int(f) for f in manifest.frames]
    for view in (str(v) for v in manifest.view):
        camera, _, mode = view.partition("/")
        mode = mode or "rgb"
        for kind in KINDS_2D:
            if kind == "poses2d" and mode != "rgb":
                continue
            for frame in frames:
                path = root / kind / camera / mode / f"{frame:05d}.npy"
                if not path.is_file():
                    continue
                files[kind] += 1
                for item in _load(path, list):
                    if not isinstance(item, dict) or "bbox" not in item or "human_name" not in item:
                        raise CaptureFormatError(path, "each entry must be a dict with 'bbox' and 'human_name'")
                    person = _person(item["human_name"], path, ids)
                    if person is None:
                        continue
                    corners = _upright_to_stored(_array(item["bbox"], (4,), path, "bbox")[:4].reshape(2, 2),
                                                 manifest, view)
                    box = np.concatenate([corners.min(axis=0), corners.max(axis=0)])
                    points = nan_points.copy()
                    if kind == "poses2d":
                        if "keypoints" not in item:
                            raise CaptureFormatError(path, "a poses2d entry without 'keypoints'")
                        kp = _array(item["keypoints"], (17, 3), path, "keypoints")[:, :3]
                        points[:, 2] = kp[:, 2]
                        points[:, 3] = 0.0
                        points[:, :2] = np.where(kp[:, 2:] > 0, _upright_to_stored(kp[:, :2], manifest, view), np.nan)
                    add(kind, view, frame, person, box, points)
    for kind in KINDS_3D:
        for frame in frames:
            path = root / kind / f"{frame:05d}.npy"
            if not path.is_file():
                continue
            files[kind] += 1
            for name, value in _load(path, dict).items():
                person = _person(name, path, ids)
                if person is None:
                    continue
                points = np.zeros((17, 4))
                if kind == "smpl":
                    if not isinstance(value, dict) or "joints" not in value:
                        raise CaptureFormatError(path, f"{name}: an smpl entry must be a dict with 'joints'")
                    joints = np.asarray(value["joints"], dtype=np.float64) if value["joints"] is not None else None
                    if joints is None or joints.shape != (17, 3):  # not COCO-17: the body model's own joints
                        continue
                    points[:, :3], points[:, 3] = joints, 1.0
                else:
                    points = _array(value, (17, 4), path, name)[:, :4].copy()
                points[points[:, 3] <= 0, :3] = np.nan
                add(kind, "", frame, person, np.full(4, np.nan), points)
    n = len(rows["kind"])
    anchor = str(manifest.sequence_config.get("anchor_ego_camera", "aria01"))
    return ReleaseAnnotations(
        kind=np.array(rows["kind"], dtype=str), view=np.array(rows["view"], dtype=str),
        frame=np.asarray(rows["frame"], dtype=np.int64), person=np.asarray(rows["person"], dtype=np.int64),
        box=np.asarray(rows["box"], dtype=np.float64).reshape(n, 4),
        points=np.asarray(rows["points"], dtype=np.float64).reshape(n, 17, 4),
        anchor=anchor, counts={k: rows["kind"].count(k) for k in KINDS}, files=files, root=str(root),
    )
