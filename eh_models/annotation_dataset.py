"""EgoFormer training samples from the annotation products of a clip (paper sec. 4-5: EgoFormer is
trained on the pipeline's own annotations of the train clips).

One sample per ``boxes_2d`` row of an ego RGB view (``aria01/rgb``, ...) that is ``visible`` and has
a camera pose at its frame: a person seen by a wearer. Inputs (``eh_models.dataset.instance_inputs``,
shared with the root estimator): the wearer's RGB, left and right images of that frame (read lazily
with OpenCV, resized to H x W, ImageNet-normalised, greyscale repeated), the box mask and the crop
(the box enlarged by ``CROP_MARGIN`` to the W:H aspect). Targets:

* root: the pelvis (mid-point of the COCO hips 11, 12) of ``poses_3d_refined`` for (person, frame),
  mapped into the RGB camera frame with ``camera_poses``, then into the *upright* camera frame
  (the camera turned by k x 90 deg about its optical axis so its y points down, ``upright_turns``;
  the images and boxes are turned with it, so the model always sees upright views) -> ``BevGrid``
  bin and Gaussian heatmap (NaN root / zero heatmap where the pelvis is unknown or off the grid).
  The sample's ``root_cam`` is this upright-frame root; ``AnnotationRecord.root_cam`` the raw one;
* body: see :func:`body_vector` (shape, 6D global orientation, 6D joint rotations); ``body_valid`` False without a valid mesh row (or ``meshes=None``);
* 2D pose: the confident keypoints of the kept ``poses_2d`` row of the same (view, frame, person),
  in heatmap pixels of the crop; joints missing, unconfident or outside the crop get weight 0.

Shapes: N samples, J = 17 joints, K body parameters.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from eh_core.boxes import Boxes2D
from eh_core.camera_poses import CameraPoses
from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.manifest import ClipManifest
from eh_core.poses import Poses2D, Poses3DRefined
from eh_models.bev import BevGrid
from eh_models.config import EgoFormerSettings
from eh_models.rotations import matrix_to_6d, rotvec_to_6d
from eh_models.dataset import (instance_inputs, pose_heatmaps, read_image, to_window, turn_points, turn_rotation,
                               upright_turns, validate_sample)

LEFT_HIP, RIGHT_HIP = 11, 12  # COCO-17
_IMAGE_CACHE = 96  # decoded images kept per dataset (3 per frame): a frame's boxes share its images


def pelvis(joints: np.ndarray) -> np.ndarray:
    """COCO-17 joints (..., 17, 3) -> pelvis (..., 3): mid-hips; NaN where a hip is NaN."""
    return (joints[..., LEFT_HIP, :] + joints[..., RIGHT_HIP, :]) / 2


def body_vector_size(meshes) -> int:
    """Length of :func:`body_vector` for a ``Meshes`` product: S + 6 + 6K."""
    return int(np.shape(meshes.shape)[1] + 6 + 6 * np.shape(meshes.pose)[1])


def body_vector(shape: np.ndarray, global_orient: np.ndarray, pose: np.ndarray, R_cam_world: np.ndarray) -> np.ndarray:
    """One mesh row as the body target (S + 6 + 6K,), the paper's parametrisation: ``[shape (S),
    global orientation in the RGB camera frame (6D of R_cam_world @ R(global_orient)), pose (K 6D
    joint rotations, flattened)]`` (6D: ``eh_models.rotations``, the first two rows of each matrix).

    The global orientation is expressed in the camera frame because that is what the wearer's
    images show (the world yaw is not observable from them); shape and the per-bone pose are
    relative quantities, the same in any frame. The translation is left out: the root is the BEV's.
    """
    orient_cam = R_cam_world @ Rotation.from_rotvec(global_orient).as_matrix()
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    return np.concatenate([np.ravel(shape), matrix_to_6d(orient_cam), rotvec_to_6d(pose).ravel()]).astype(np.float32)


@dataclass(frozen=True)
class AnnotationRecord:
    """The numbers of one sample; its images are read when the sample is asked for."""

    clip: str
    view: str
    frame: int
    person: int
    rgb_path: Path
    left_path: Path
    right_path: Path
    box: np.ndarray  # (4,) [x0, y0, x1, y1] RGB pixels
    root_cam: np.ndarray  # (3,) pelvis in the RGB camera frame, NaN if unknown
    turns: int  # quarter turns that make this frame's RGB camera upright (``upright_turns``)
    root_height_m: float  # pelvis height above the ground plane, NaN if unknown
    joints_image: np.ndarray  # (J, 2) RGB pixels, NaN for missing / unconfident
    body: np.ndarray  # (K,)
    body_valid: bool


class AnnotationEgoFormerDataset:
    """Map-style ``EgoFormerDataset`` over ``AnnotationRecord`` s (see the module docstring)."""

    def __init__(self, config: EgoFormerSettings, records: Sequence[AnnotationRecord], skipped: dict | None = None) -> None:
        self.config = config
        self.records = list(records)
        self.skipped = dict(skipped or {})
        """Reason -> number of ego RGB boxes left out (not visible, no camera pose)."""
        self.grid = BevGrid.from_config(config)
        self._images: OrderedDict[tuple[Path, bool], np.ndarray] = OrderedDict()

    def __len__(self) -> int:
        return len(self.records)

    @property
    def clips(self) -> list[str]:
        return sorted({r.clip for r in self.records})

    @property
    def root_height_m(self) -> float:
        """Median pelvis height above the ground over the samples (NaN if none is known)."""
        heights = np.array([r.root_height_m for r in self.records], dtype=np.float64)
        return float(np.nanmedian(heights)) if np.isfinite(heights).any() else float("nan")

    def fingerprint(self) -> str:
        """A hash of every record's numbers and image paths: equal datasets, equal fingerprints."""
        digest = hashlib.sha256()
        for r in self.records:
            digest.update(f"{r.clip}|{r.view}|{r.frame}|{r.person}|{r.rgb_path}|{r.body_valid}".encode())
            for a in (r.box, r.root_cam, r.joints_image, r.body):
                digest.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return digest.hexdigest()

    def _image(self, path: Path, grey: bool) -> np.ndarray:
        key = (path, grey)
        if key in self._images:
            self._images.move_to_end(key)
            return self._images[key]
        image = read_image(path, grey=grey)
        self._images[key] = image
        if len(self._images) > _IMAGE_CACHE:
            self._images.popitem(last=False)
        return image

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < len(self.records):
            raise IndexError(f"index {index} out of range for {len(self.records)} samples")
        r = self.records[index]
        c = self.config
        rgb = self._image(r.rgb_path, False)
        inputs, windows = instance_inputs(rgb, self._image(r.left_path, True), self._image(r.right_path, True),
                                          r.box[None], c, turns=r.turns)
        sample = {k: v[0] for k, v in inputs.items()}
        root = torch.from_numpy((turn_rotation(r.turns) @ r.root_cam).astype(np.float32))[None]
        bins, bev, _ = self.grid.targets(root, c.bev_sigma_bins)
        hh, hw = c.heatmap_size
        joints_turned = turn_points(r.joints_image, r.turns, (rgb.shape[1], rgb.shape[0]))
        joints = to_window(joints_turned, windows[0], (hw, hh)).astype(np.float32)
        outside = (joints[:, 0] < -0.5) | (joints[:, 0] > hw - 0.5) | (joints[:, 1] < -0.5) | (joints[:, 1] > hh - 0.5)
        joints[outside] = np.nan  # a heatmap cannot show a joint outside the crop: weight 0
        joints_t = torch.from_numpy(joints)
        pose, weights = pose_heatmaps(joints_t, (hh, hw), c.pose_sigma_px)
        body = r.body if r.body_valid else np.zeros(c.num_body_params, np.float32)
        sample.update({
            "root_cam": root[0], "bev_bin": bins[0], "bev": bev[0],
            "body": torch.from_numpy(np.asarray(body, np.float32)), "body_valid": torch.tensor(bool(r.body_valid)),
            "joints_2d": joints_t, "pose": pose, "joint_weights": weights,
        })
        validate_sample(sample, c, f"{r.clip} {r.view} frame {r.frame} person {r.person}")
        return sample


class ConcatEgoFormerDataset(torch.utils.data.ConcatDataset):
    """Several clips' datasets as one ``EgoFormerDataset`` (they must share one config)."""

    def __init__(self, datasets: Sequence[AnnotationEgoFormerDataset]) -> None:
        datasets = list(datasets)
        if not datasets:
            raise ValueError("no datasets to concatenate")
        if any(d.config != datasets[0].config for d in datasets):
            raise ValueError("datasets to concatenate were built with different configs")
        super().__init__(datasets)
        self.config = datasets[0].config

    @property
    def clips(self) -> list[str]:
        return sorted({c for d in self.datasets for c in d.clips})

    @property
    def root_height_m(self) -> float:
        heights = np.array([r.root_height_m for d in self.datasets for r in d.records], dtype=np.float64)
        return float(np.nanmedian(heights)) if np.isfinite(heights).any() else float("nan")

    def fingerprint(self) -> str:
        return hashlib.sha256("".join(d.fingerprint() for d in self.datasets).encode()).hexdigest()


def _rows_by(keys: list[tuple]) -> dict[tuple, int]:
    return {k: i for i, k in enumerate(keys)}


def build_annotation_dataset(capture_dir: str | Path, manifest: ClipManifest, camera_poses: CameraPoses,
                             boxes_2d: Boxes2D, poses_3d_refined: Poses3DRefined, poses_2d: Poses2D,
                             meshes, config: EgoFormerSettings) -> AnnotationEgoFormerDataset:
    """The samples of one clip (module docstring). ``meshes``: an ``eh_core.meshes.Meshes`` product
    or None (then every ``body_valid`` is False). With meshes, ``config.num_body_params`` must be
    ``body_vector_size(meshes)`` (an empty product counts as None). Raises CaptureFormatError naming a missing image file, ValueError
    for a body size mismatch."""
    root = Path(capture_dir)
    if meshes is not None and meshes.num_rows == 0:
        meshes = None  # every track skipped: no body targets, whatever the body model's size
    views = {str(v): (str(d), str(s), str(i)) for v, d, s, i in
             zip(manifest.view, manifest.device, manifest.stream, manifest.image_dir)}
    image_dir = {v: i for v, (_, _, i) in views.items()}
    ego_rgb = {v for v, (_, s, _) in views.items() if s == "rgb" and v.endswith("/rgb")}
    if meshes is not None and body_vector_size(meshes) != config.num_body_params:
        raise ValueError(f"{manifest.clip}: meshes give {body_vector_size(meshes)} body parameters, "
                         f"config.num_body_params is {config.num_body_params}")
    refined = _rows_by(list(zip(poses_3d_refined.person.tolist(), poses_3d_refined.frame.tolist())))
    p2_keys = list(zip(np.asarray(poses_2d.view).astype(str).tolist(), poses_2d.frame.tolist(), poses_2d.person.tolist()))
    p2 = _rows_by(p2_keys)
    mesh_rows = _rows_by(list(zip(meshes.person.tolist(), meshes.frame.tolist()))) if meshes is not None else {}
    normal, offset = camera_poses.ground_plane
    records, skipped = [], {"not_visible": 0, "no_camera_pose": 0}
    box_views = np.asarray(boxes_2d.view).astype(str)
    for i in np.flatnonzero(np.isin(box_views, sorted(ego_rgb))):
        view, frame, person = box_views[i], int(boxes_2d.frame[i]), int(boxes_2d.person[i])
        box = boxes_2d.boxes[i].astype(np.float64)
        if not bool(boxes_2d.visible[i]) or not np.isfinite(box).all():
            skipped["not_visible"] += 1
            continue
        try:
            camera = camera_poses.posed_camera(view, frame)
        except KeyError:
            skipped["no_camera_pose"] += 1
            continue
        device = view.split("/")[0]
        paths = [root / image_dir[f"{device}/{s}"] / f"{frame:05d}.jpg" for s in ("rgb", "left", "right")]
        for path in paths:
            if not path.is_file():
                raise CaptureFormatError(path, f"image of {view.split('/')[0]} frame {frame} not found")
        root_world = np.full(3, np.nan)
        if (person, frame) in refined:
            root_world = pelvis(poses_3d_refined.joints[refined[(person, frame)]])
        root_cam = camera.world_to_camera(root_world[None])[0] if np.isfinite(root_world).all() else np.full(3, np.nan)
        joints = np.full((config.num_joints, 2), np.nan)
        j = p2.get((view, frame, person))
        if j is not None and bool(poses_2d.kept[j]):
            ok = np.asarray(poses_2d.confident[j], bool) & np.isfinite(poses_2d.keypoints[j, :, :2]).all(-1)
            joints[ok] = poses_2d.keypoints[j, ok, :2]
        body, body_valid = np.zeros(config.num_body_params, np.float32), False
        m = mesh_rows.get((person, frame))
        if m is not None and bool(meshes.valid[m]):
            body = body_vector(meshes.shape[m], meshes.global_orient[m], meshes.pose[m], camera.R)
            body_valid = bool(np.isfinite(body).all())
            body = body if body_valid else np.zeros(config.num_body_params, np.float32)
        records.append(AnnotationRecord(
            clip=manifest.clip, view=view, frame=frame, person=person, rgb_path=paths[0], left_path=paths[1],
            right_path=paths[2], box=box, root_cam=root_cam.astype(np.float64),
            turns=upright_turns(camera.R, normal),
            root_height_m=float(normal @ root_world + offset), joints_image=joints, body=body, body_valid=body_valid,
        ))
    return AnnotationEgoFormerDataset(config, records, skipped)


def body_params_for(meshes_by_clip: dict, default: int) -> int:
    """``config.num_body_params`` for these clips' meshes: ``body_vector_size`` of the first
    product with a fitted body (all clips must agree), ``default`` when none has one."""
    sizes = {clip: body_vector_size(m) for clip, m in meshes_by_clip.items() if m is not None and m.num_rows}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"meshes of different body models (body vector sizes {sizes})")
    return next(iter(sizes.values())) if sizes else default
