"""``eh synth --layout release``: a synthetic capture laid out as the EgoHumans release is
(docs/capture-format.md, both layouts side by side).

What changes from our layout (the rendering, VIO and people are the same for the same seed):

- Aria images stored **upright** (the rendered sensor image turned 90 degrees clockwise); the
  calib files keep the sensor lens; ``gt/`` and ``estimates/`` describe the stored images
  (:func:`upright_ground_truth`); ``metadata.json`` says ``"aria_orientation": "upright"``.
- ``colmap/workplace``: a COLMAP text model made from the true cameras in an arbitrary
  similarity frame (``COLMAP_FROM_WORLD``): every exo camera at frame 1, every other RGB frame
  (``ariaNN/rgb/%05d.jpg``), floor points with 1 cm noise and clutter; and the release's two
  alignment files from the true VIO -> world transforms.
- ``processed_data`` from the ground truth in the official array layouts
  (``eh_core.release_annotations``), 3D in the anchor's Aria world.
- An official-style sequence YAML, ``<clip>.yaml``.
- No ``mps/`` and no ``exo/camNN/intrinsics.json`` (the release has neither).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from eh_core.calibration.alignment import Similarity
from eh_core.cameras import AriaFisheye624Camera
from eh_core.cameras.colmap_lens import pad_params
from eh_core.cameras.orientation import sensor_to_upright_pixels, upright_params, upright_T_world_cam
from eh_core.cameras.readers import camera_to_colmap
from eh_core.cameras.transforms import invert_rigid
from eh_core.capture import ColmapCamera, ColmapImage, ColmapModel, ColmapPoint3D, write_colmap_text
from eh_core.capture._textio import atomic_write_text
from eh_core.capture.alignment_files import write_alignment_files
from eh_core.capture.groundtruth import GroundTruth
from eh_core.drawing import person_colour

LAYOUTS = ("ours", "release")
ANCHOR = "aria01"  # official default ANCHOR_EGO_CAMERA
# The made-up COLMAP frame: world -> model (any similarity; COLMAP has its own scale and axes).
COLMAP_FROM_WORLD = Similarity(0.37, Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix(),
                               np.array([3.0, -1.0, 7.0]))
EGO_FRAME_STEP = 2  # RGB frames in the model: every other frame
FLOOR_POINTS = 400


def upright_ground_truth(gt: GroundTruth) -> GroundTruth:
    """``gt`` with every ego view described for its upright stored image: lens
    (``upright_params``, size swapped), camera frame (``T_world_cam @ R^T``), 2D boxes and
    joints turned with the image (``(Hs - 1 - y, x)``)."""
    cams = gt.cameras
    params, width, height = cams.params.copy(), cams.width.copy(), cams.height.copy()
    T_device_cam = cams.T_device_cam.copy()
    sensor_height = {}
    for i, view in enumerate(cams.view):
        if cams.kind[i] != "ego":
            continue
        lens = cams.camera_model(str(view))
        sensor_height[str(view)] = lens.height
        upright = AriaFisheye624Camera(upright_params(lens.params, lens.height), lens.height, lens.width)
        _, p = camera_to_colmap(upright)
        params[i] = pad_params(p)
        width[i], height[i] = upright.width, upright.height
        T_device_cam[i] = upright_T_world_cam(cams.T_device_cam[i])
    cameras = dataclasses.replace(cams, params=params, width=width, height=height, T_device_cam=T_device_cam)
    ego_poses = dataclasses.replace(gt.ego_poses, T_world_cam=upright_T_world_cam(gt.ego_poses.T_world_cam))

    def turn_boxes(view_col, boxes):
        out = np.array(boxes, copy=True)
        for view, h in sensor_height.items():
            rows = np.flatnonzero(view_col == view)
            corners = sensor_to_upright_pixels(np.asarray(boxes[rows], np.float64).reshape(-1, 2, 2), h)
            out[rows] = np.concatenate([corners.min(axis=1), corners.max(axis=1)], axis=1)
        return out

    boxes = dataclasses.replace(gt.boxes2d, box_visible=turn_boxes(gt.boxes2d.view, gt.boxes2d.box_visible),
                                box_full=turn_boxes(gt.boxes2d.view, gt.boxes2d.box_full))
    joints = np.array(gt.joints2d.joints, copy=True)
    for view, h in sensor_height.items():
        rows = np.flatnonzero(gt.joints2d.view == view)
        joints[rows] = sensor_to_upright_pixels(gt.joints2d.joints[rows], h)
    joints2d = dataclasses.replace(gt.joints2d, joints=joints)
    return dataclasses.replace(gt, cameras=cameras, ego_poses=ego_poses, boxes2d=boxes, joints2d=joints2d)


def write_release_files(root: Path, gt: GroundTruth, clip: str, seed: int) -> None:
    """The release's extra files into ``root`` (module docstring); ``gt`` in the stored
    orientation (:func:`upright_ground_truth`)."""
    _write_workplace(root / "colmap" / "workplace", gt, seed)
    _write_processed_data(root / "processed_data", gt)
    _write_sequence_config(root / f"{clip}.yaml", clip)


def _write_workplace(folder: Path, gt: GroundTruth, seed: int) -> None:
    cams = gt.cameras
    cameras, images = {}, {}
    for i, view in enumerate(cams.view):
        view = str(view)
        if not (cams.kind[i] == "exo" or view.endswith("/rgb")):
            continue
        cid = len(cameras) + 1
        cameras[cid] = ColmapCamera(cid, str(cams.model[i]), int(cams.width[i]), int(cams.height[i]),
                                    cams.camera_params(view))
        frames = [int(gt.frames[0])] if cams.kind[i] == "exo" else [int(f) for f in gt.frames[::EGO_FRAME_STEP]]
        for f in frames:
            T_cam_model = COLMAP_FROM_WORLD.apply_to_poses(invert_rigid(gt.T_world_cam(view, f)))
            images[len(images) + 1] = ColmapImage.from_pose(len(images) + 1, T_cam_model, cid, f"{view}/{f:05d}.jpg")
    rng = np.random.default_rng([seed, 0x5F3])
    floor = np.c_[rng.uniform(-5, 5, (FLOOR_POINTS, 2)), rng.normal(0, 0.01, FLOOR_POINTS)]
    clutter = rng.uniform([-5, -5, 0.3], [5, 5, 3.0], (FLOOR_POINTS // 3, 3))
    xyz = COLMAP_FROM_WORLD.apply(np.r_[floor, clutter])
    points = {k + 1: ColmapPoint3D(k + 1, p, np.array([128, 128, 128], np.uint8), 0.5) for k, p in enumerate(xyz)}
    write_colmap_text(ColmapModel(cameras, images, points), folder)
    write_alignment_files(folder, {str(d): COLMAP_FROM_WORLD.matrix @ T
                                   for d, T in zip(gt.devices.device, gt.devices.T_world_vio)})


def _save(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.array(obj, dtype=object) if isinstance(obj, list) else obj, allow_pickle=True)


def _write_processed_data(folder: Path, gt: GroundTruth) -> None:
    """bboxes / poses2d of every view and frame, poses3d / refine_poses3d / fit_poses3d / smpl
    per frame, from the truth (official layouts: ``eh_core.release_annotations``)."""
    names = {int(p): str(d) for p, d in zip(gt.persons.person_id, gt.persons.device)}
    frames = [int(f) for f in gt.frames]
    b, j2 = gt.boxes2d, gt.joints2d
    visible = np.all(np.isfinite(b.box_visible), axis=1)
    for view in (str(v) for v in gt.cameras.view):
        camera, _, mode = view.partition("/")
        mode = mode or "rgb"
        for frame in frames:
            rows = np.flatnonzero((b.view == view) & (b.frame == frame) & visible)
            items, poses = [], []
            for r in rows:
                person = int(b.person_id[r])
                colour = list(person_colour(person))
                entry = {"bbox": np.r_[np.asarray(b.box_visible[r], np.float64), 1.0], "human_name": names[person],
                         "human_id": person, "color": colour}
                items.append(entry)
                kp = np.zeros((17, 3))
                seen = np.asarray(j2.visible[r], bool)
                kp[seen, :2] = j2.joints[r][seen]
                kp[seen, 2] = 1.0
                poses.append({**entry, "keypoints": kp})
            _save(folder / "bboxes" / camera / mode / f"{frame:05d}.npy", items)
            if mode == "rgb":
                _save(folder / "poses2d" / camera / mode / f"{frame:05d}.npy", poses)
    anchor = int(np.flatnonzero(gt.devices.device == ANCHOR)[0])
    to_anchor = invert_rigid(gt.devices.T_world_vio[anchor])  # true world -> the anchor's Aria world
    joints = gt.joints3d
    for frame in frames:
        rows = np.flatnonzero(joints.frame == frame)
        per_person = {}
        for r in rows:
            arr = np.ones((17, 4))
            arr[:, :3] = joints.joints[r] @ to_anchor[:3, :3].T + to_anchor[:3, 3]
            per_person[names[int(joints.person_id[r])]] = arr
        for kind in ("poses3d", "refine_poses3d", "fit_poses3d"):
            _save(folder / kind / f"{frame:05d}.npy", per_person)
        _save(folder / "smpl" / f"{frame:05d}.npy",
              {name: {"joints": arr[:, :3].copy(), "epoch_loss": 0.0, "vertices": None, "model": "anny"}
               for name, arr in per_person.items()})


def _write_sequence_config(path: Path, clip: str) -> None:
    atomic_write_text(path, f"""SEQUENCE: '{clip}'
INVALID_ARIAS: []
INVALID_EXOS: []

CALIBRATION:
  MANUAL_EXO_CAMERAS: []
  MANUAL_INTRINSICS_OF_EXO_CAMERAS: []
  MANUAL_INTRINSICS_FROM_EXO_CAMERAS: []
  ANCHOR_EGO_CAMERA: '{ANCHOR}'
""")
