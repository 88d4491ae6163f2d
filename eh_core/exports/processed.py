"""The official EgoHumans ``processed_data`` layout (rawalkhirodkar/egohumans,
``egohumans/lib/datasets/ego_exo_scene.py``, class ``EgoExoScene``), so the official tools and
loaders read our annotations::

    processed_data/
      bboxes/<camera>/<mode>/%05d.npy     list of dicts (EgoExoScene.get_bboxes / load_bboxes)
      poses2d/<camera>/rgb/%05d.npy       list of dicts (PoseModel.get_poses2d; EgoExoScene.update)
      poses3d/%05d.npy                    {human_name: (17, 4)} (Triangulator.run; EgoExoScene.update)
      refine_poses3d/%05d.npy             {human_name: (17, 4)} (EgoExoScene.init_fit_pose3d)
      smpl/%05d.npy                       {human_name: dict} (EgoExoScene.init_smpl_trajectory_collision)

``<camera>`` is ``cam01`` (mode ``rgb``) or ``aria01`` (modes ``rgb``, ``left``, ``right``),
``%05d`` the frame index (the image number, 1-based as in the release; the official
``time_stamp``). Every file is ``np.save(path, obj, allow_pickle=True)`` of a list or dict,
read back as the official code does: ``np.load(path, allow_pickle=True).tolist()`` (a list) or
``.item()`` (a dict). ``human_name`` is the Aria device the person wears (``aria01``), the
official key; ``human_id`` our person id.

Layouts (details and what differs from the release in ``docs/exports.md``):

* bbox dict: ``bbox`` (5,) f8 ``[x1, y1, x2, y2, 1]``, ``human_name``, ``human_id``, ``color``
  (BGR list). Only the visible boxes of ``boxes_2d`` (those handed to the pose estimator).
* pose2d dict: the bbox dict plus ``keypoints`` (17, 3) ``x, y, score``; every ``poses_2d`` row
  of the view (dropped ones too, as the official list keeps dummy poses), NaN -> 0.
* Ego views: the official 2D results are in the upright "human" frame (the Aria image rotated
  90 deg clockwise): ``x_h = W - y, y_h = x`` with ``W`` the upright image's width, i.e. the
  sensor image's height (inverse of ``AriaCamera.get_rotated_pose2d``,
  ``egohumans/lib/datasets/aria_camera.py``). A capture storing the sensor orientation has its
  ego boxes and keypoints rotated on export (and back by :func:`read_processed_data`); an
  upright capture (the release layout) is in that frame already and is written as it is.
* poses3d / refine_poses3d: ``[:, :3]`` the joint (world metres, our world: z up), ``[:, 3]``
  1 where valid (poses3d: triangulated; refined: not NaN), else the row is zeros (official).
* smpl dict: ``global_orient`` (3,), ``transl`` (3,), ``body_pose`` (3K,), ``betas`` (S,),
  ``epoch_loss`` (the frame's joint fit error, m), ``vertices`` (V, 3) f4, ``joints``
  (17, 3), ``model`` (``anny`` / ``smpl``; the release's is SMPL, K = 23, S = 10).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from eh_core.boxes import Boxes2D
from eh_core.capture.manifest import ClipManifest
from eh_core.drawing import person_colour
from eh_core.exports.files import ExportFiles, export_files, staged_dir
from eh_core.meshes import Meshes
from eh_core.poses import Poses2D, Poses3D, Poses3DRefined

SUBDIRS = ("bboxes", "poses2d", "poses3d", "refine_poses3d", "smpl")


def human_names(manifest: ClipManifest) -> dict[int, str]:
    """person id -> the official ``human_name``: the device the person wears (``person07`` otherwise)."""
    return {int(p): str(d) for d, p in manifest.wearers.items()}


def _name(names: dict[int, str], person: int) -> str:
    return names.get(int(person), f"person{int(person):02d}")


def camera_and_mode(view: str) -> tuple[str, str]:
    """``cam01`` -> (cam01, rgb); ``aria01/left`` -> (aria01, left)."""
    device, _, stream = view.partition("/")
    return device, stream or "rgb"


def to_human_frame(xy: np.ndarray, width: int) -> np.ndarray:
    """(..., 2) image pixels -> the official upright ego frame: ``x_h = W - y, y_h = x``."""
    out = np.empty_like(xy)
    out[..., 0] = width - xy[..., 1]
    out[..., 1] = xy[..., 0]
    return out


def from_human_frame(xy: np.ndarray, width: int) -> np.ndarray:
    """Inverse of :func:`to_human_frame` (``AriaCamera.get_rotated_pose2d``): ``x = y_h, y = W - x_h``."""
    out = np.empty_like(xy)
    out[..., 0] = xy[..., 1]
    out[..., 1] = width - xy[..., 0]
    return out


def human_frame_width(manifest: ClipManifest, view: str) -> int:
    """``W`` of :func:`to_human_frame` for a sensor-oriented view: the upright image's width,
    which is the stored (sensor) image's height."""
    return int(manifest.height[list(map(str, manifest.view)).index(view)])


def _rotated(manifest: ClipManifest, camera: str) -> bool:
    """Whether a view's 2D is turned to the human frame: ego views of a sensor-oriented capture."""
    return camera.startswith("aria") and manifest.aria_orientation == "sensor"


def _box_to_human(box: np.ndarray, width: int) -> np.ndarray:
    corners = to_human_frame(np.asarray(box, dtype=float).reshape(2, 2), width)
    return np.concatenate([corners.min(axis=0), corners.max(axis=0)])


def _save(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.array(obj, dtype=object) if isinstance(obj, list) else obj, allow_pickle=True)


def _bbox_dict(box, person: int, names: dict[int, str]) -> dict:
    b, g, r = person_colour(person)
    return {"bbox": np.array([*np.asarray(box, dtype=float), 1.0]), "human_name": _name(names, person),
            "human_id": int(person), "color": [b, g, r]}


def _poses3d_dict(joints: np.ndarray, valid: np.ndarray, person: np.ndarray, names) -> dict:
    out = {}
    for j, v, p in zip(joints, valid, person):
        arr = np.zeros((17, 4))
        arr[v, :3] = j[v]
        arr[v, 3] = 1.0
        out[_name(names, p)] = arr
    return out


def write_processed_data(out_dir: str | Path, manifest: ClipManifest, boxes: Boxes2D, poses2d: Poses2D,
                         poses3d: Poses3D, refined: Poses3DRefined, meshes: Meshes | None = None,
                         vertices: Callable[[int], np.ndarray] | None = None) -> ExportFiles:
    """Write ``out_dir/processed_data/...`` (module docstring) atomically. ``vertices(person)``
    -> (T, V, 3) for ``meshes.rows(person)`` (the body model's vertices); without ``meshes`` the
    ``smpl`` folder is left out. Summary: files per folder."""
    names = human_names(manifest)
    sizes = {str(v): human_frame_width(manifest, str(v)) for v in manifest.view}
    frames = [int(f) for f in manifest.frames]
    counts = dict.fromkeys(SUBDIRS, 0)
    with staged_dir(out_dir) as tmp:
        root = tmp / "processed_data"
        for view in (str(v) for v in manifest.view):
            camera, mode = camera_and_mode(view)
            ego = _rotated(manifest, camera)
            vb = np.flatnonzero((boxes.view == view) & boxes.visible)
            vp = np.flatnonzero(poses2d.view == view)
            for frame in frames:
                items = []
                for r in vb[boxes.frame[vb] == frame]:
                    box = _box_to_human(boxes.boxes[r], sizes[view]) if ego else boxes.boxes[r]
                    items.append(_bbox_dict(box, int(boxes.person[r]), names))
                _save(root / "bboxes" / camera / mode / f"{frame:05d}.npy", items)
                counts["bboxes"] += 1
                if mode != "rgb":
                    continue
                results = []
                for r in vp[poses2d.frame[vp] == frame]:
                    kp = np.nan_to_num(poses2d.keypoints[r].copy())
                    box = poses2d.box[r]
                    if ego:
                        kp[:, :2] = np.where(kp[:, 2:] > 0, to_human_frame(kp[:, :2], sizes[view]), 0.0)
                        box = _box_to_human(box, sizes[view])
                    item = _bbox_dict(box, int(poses2d.person[r]), names)
                    item["keypoints"] = kp
                    results.append(item)
                _save(root / "poses2d" / camera / mode / f"{frame:05d}.npy", results)
                counts["poses2d"] += 1
        for frame in frames:
            r3 = np.flatnonzero(poses3d.frame == frame)
            _save(root / "poses3d" / f"{frame:05d}.npy",
                  _poses3d_dict(poses3d.joints[r3], poses3d.valid[r3], poses3d.person[r3], names))
            rr = np.flatnonzero(refined.frame == frame)
            _save(root / "refine_poses3d" / f"{frame:05d}.npy",
                  _poses3d_dict(refined.joints[rr], np.isfinite(refined.joints[rr]).all(axis=2), refined.person[rr], names))
            counts["poses3d"] += 1
            counts["refine_poses3d"] += 1
        if meshes is not None:
            per_frame: dict[int, dict] = {f: {} for f in frames}
            for person in meshes.persons():
                rows = meshes.rows(person)
                verts = vertices(person) if vertices is not None else None
                for k, r in enumerate(rows):
                    frame = int(meshes.frame[r])
                    if frame not in per_frame:
                        continue
                    err = float(meshes.joint_error_m[r])
                    per_frame[frame][_name(names, person)] = {
                        "global_orient": meshes.global_orient[r].copy(), "transl": meshes.transl[r].copy(),
                        "body_pose": meshes.pose[r].reshape(-1).copy(), "betas": meshes.shape[r].copy(),
                        "epoch_loss": err if np.isfinite(err) else 0.0,
                        "vertices": verts[k].astype(np.float32) if verts is not None else None,
                        "joints": meshes.joints[r].copy(), "model": meshes.model}
            for frame, content in per_frame.items():
                _save(root / "smpl" / f"{frame:05d}.npy", content)
                counts["smpl"] += 1
    return export_files(Path(out_dir), "egohumans", {f"{k}_files": v for k, v in counts.items()})


def read_processed_data(processed_dir: str | Path, manifest: ClipManifest) -> dict[str, dict]:
    """Read a ``processed_data`` folder the way the official loaders do (``np.load(...,
    allow_pickle=True)`` then ``.tolist()`` / ``.item()``) into plain arrays in our conventions
    (ego 2D back in the image frame, persons by id):

    ``bboxes[(view, frame)]`` -> list of (person, (4,) box); ``poses2d[(view, frame)]`` -> list of
    (person, (17, 3)); ``poses3d`` / ``refine_poses3d[frame]`` -> {person: (17, 4)};
    ``smpl[frame]`` -> {person: dict}.
    """
    root = Path(processed_dir)
    ids = {name: p for p, name in human_names(manifest).items()}
    sizes = {str(v): human_frame_width(manifest, str(v)) for v in manifest.view}
    person = lambda item_or_name: ids[item_or_name] if isinstance(item_or_name, str) else item_or_name  # noqa: E731
    out: dict[str, dict] = {k: {} for k in SUBDIRS}
    for view in (str(v) for v in manifest.view):
        camera, mode = camera_and_mode(view)
        ego = _rotated(manifest, camera)
        for frame in manifest.frames:
            items = np.load(root / "bboxes" / camera / mode / f"{int(frame):05d}.npy", allow_pickle=True).tolist()
            out["bboxes"][(view, int(frame))] = [
                (person(i["human_name"]), _box_from_human(i["bbox"][:4], sizes[view]) if ego else i["bbox"][:4]) for i in items]
            path = root / "poses2d" / camera / mode / f"{int(frame):05d}.npy"
            if mode == "rgb" and path.is_file():
                results = []
                for i in np.load(path, allow_pickle=True).tolist():
                    kp = np.array(i["keypoints"], dtype=float)
                    if ego:
                        kp[:, :2] = np.where(kp[:, 2:] > 0, from_human_frame(kp[:, :2], sizes[view]), 0.0)
                    results.append((person(i["human_name"]), kp))
                out["poses2d"][(view, int(frame))] = results
    for sub in ("poses3d", "refine_poses3d", "smpl"):
        for frame in manifest.frames:
            path = root / sub / f"{int(frame):05d}.npy"
            if path.is_file():
                out[sub][int(frame)] = {person(k): v for k, v in np.load(path, allow_pickle=True).item().items()}
    return out


def _box_from_human(box: np.ndarray, width: int) -> np.ndarray:
    corners = from_human_frame(np.asarray(box, dtype=float).reshape(2, 2), width)
    return np.concatenate([corners.min(axis=0), corners.max(axis=0)])
