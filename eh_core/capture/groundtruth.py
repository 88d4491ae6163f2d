"""Ground truth of a synthetic capture: ``gt/*.parquet`` (see docs/capture-format.md, ``gt/``).

Every file holds one :class:`~eh_core.products.Product` written by ``Product.to_table``. The
frame of every pose is the simulator's true world (metres, z up, ground plane z = 0); pixels
follow the project convention (pixel (0, 0) is the centre of the top-left pixel).

Files and records:
    cameras.parquet        GTCameras         one row per view: lens model, size, mounting, exo pose
    ego_poses.parquet      GTEgoPoses        one row per (ego view, frame): T_world_cam
    devices.parquet        GTDevices         one row per Aria device: wearer, true T_world_vio
    device_poses.parquet   GTDevicePoses     one row per (device, frame): true device/head pose, VIO drift
    persons.parquet        GTPersons         one row per person: wearer device, phenotype, height, colours
    mesh_faces.parquet     GTMeshFaces       one row per body-mesh triangle (shared by all persons)
    body_params.parquet    GTBodyParams      one row per (person, frame): Anny pose + root transform
    joints3d.parquet       GTJoints3D        one row per (person, frame): COCO-17 world joints
    boxes2d.parquet        GTBoxes2D         one row per (view, frame, person) that the view can see
    joints2d.parquet       GTJoints2D        rows aligned with boxes2d: projected joints + visibility
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import TypeVar

import numpy as np
import pyarrow.parquet as pq

from eh_core.capture.errors import CaptureFormatError
from eh_core.products import Product, ProductSchemaError

PR = TypeVar("PR", bound=Product)

# Parquet settings that keep the bytes a pure function of the table (no timestamps in Parquet;
# zstd at a fixed level is deterministic).
_PARQUET_OPTIONS = dict(compression="zstd", compression_level=9, use_dictionary=True)


def write_product_file(path: str | os.PathLike[str], product: Product) -> Path:
    """Write ``product`` as one Parquet file, atomically (temp file in the folder + os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        pq.write_table(product.to_table(), tmp, **_PARQUET_OPTIONS)
        os.chmod(tmp, 0o644)  # mkstemp creates private files; products are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_product_file(path: str | os.PathLike[str], cls: type[PR]) -> PR:
    """Read a Parquet file written by :func:`write_product_file` as ``cls``.

    Raises CaptureFormatError naming the file when it is missing, not Parquet, or holds another
    product / schema version.
    """
    path = Path(path)
    if not path.is_file():
        raise CaptureFormatError(path, f"file not found (expected a {cls.__name__} table)")
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise CaptureFormatError(path, f"not a readable Parquet file: {exc}") from None
    try:
        return cls.from_table(table)
    except (ProductSchemaError, KeyError, ValueError) as exc:
        raise CaptureFormatError(path, str(exc)) from None


# --------------------------------------------------------------------------- cameras


@dataclasses.dataclass(frozen=True)
class GTCameras(Product):
    """One row per view (V views: exo cameras and the three streams of every Aria device).

    Columns:
        view         (V,) str     ``cam01`` or ``aria01/rgb`` | ``aria01/left`` | ``aria01/right``
        device       (V,) str     ``cam01`` or ``aria01``
        kind         (V,) str     ``exo`` or ``ego``
        stream       (V,) str     ``""`` (exo), ``rgb``, ``left``, ``right``
        model        (V,) str     COLMAP camera model: ``OPENCV_FISHEYE`` (exo) or
                                  ``RAD_TAN_THIN_PRISM_FISHEYE`` (Aria FisheyeRadTanThinPrism)
        width        (V,) int     image size in pixels
        height       (V,) int
        num_params   (V,) int     how many entries of ``params`` are used (8 or 16)
        params       (V, 16) f8   COLMAP parameters, order and pixel convention (principal point
                                  +0.5), NaN-padded: ``OPENCV_FISHEYE`` ``[fx, fy, cx, cy, k1..k4]``,
                                  ``RAD_TAN_THIN_PRISM_FISHEYE`` ``[f, f, cu, cv, k0..k5, p0, p1,
                                  s0..s3]``; ``camera_model(view)`` rebuilds the lens
                                  (``eh_core.cameras.readers.camera_from_colmap``)
        T_device_cam (V, 4, 4) f8 camera -> device (identity for exo: the camera is its own device)
        T_world_cam  (V, 4, 4) f8 camera -> true world for static (exo) cameras; NaN for ego views
                                  (their per-frame poses are in GTEgoPoses)
        exposure     (V,) f4      exposure gain the view was rendered with (linear radiance
                                  times this before the sRGB curve; cameras differ by +-10 %)
    Attributes:
        fps          frame rate (Hz), shared by all views
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    device: np.ndarray
    kind: np.ndarray
    stream: np.ndarray
    model: np.ndarray
    width: np.ndarray
    height: np.ndarray
    num_params: np.ndarray
    params: np.ndarray
    T_device_cam: np.ndarray
    T_world_cam: np.ndarray
    exposure: np.ndarray
    fps: float

    def index(self, view: str) -> int:
        hits = np.flatnonzero(self.view == view)
        if hits.size != 1:
            raise KeyError(f"view {view!r} not in GTCameras (views: {self.view.tolist()})")
        return int(hits[0])

    def camera_params(self, view: str) -> np.ndarray:
        """``(num_params,)`` COLMAP parameters of ``view`` (no padding)."""
        i = self.index(view)
        return self.params[i, : int(self.num_params[i])].copy()

    def camera_model(self, view: str):
        """The lens of ``view`` as an ``eh_core.cameras`` model (project pixel convention)."""
        from eh_core.cameras.readers import camera_from_colmap

        i = self.index(view)
        return camera_from_colmap(str(self.model[i]), int(self.width[i]), int(self.height[i]),
                                  self.camera_params(view))


@dataclasses.dataclass(frozen=True)
class GTEgoPoses(Product):
    """One row per (ego view, frame): the true pose of that Aria camera.

    Columns (N = ego views x frames):
        view         (N,) str
        device       (N,) str
        frame        (N,) int       frame index (the ``%05d`` of the image files, 1-based)
        T_world_cam  (N, 4, 4) f8   camera -> true world
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    device: np.ndarray
    frame: np.ndarray
    T_world_cam: np.ndarray


@dataclasses.dataclass(frozen=True)
class GTDevices(Product):
    """One row per Aria device (D devices).

    Columns:
        device       (D,) str
        person_id    (D,) int       the wearer
        T_world_vio  (D, 4, 4) f8   the true alignment of this device's VIO world into the true
                                    world at the first frame (before drift)
    Attributes:
        drift_translation_m_per_sqrt_s   random-walk sigma of the simulated VIO position drift
        drift_yaw_deg_per_sqrt_s         random-walk sigma of the simulated VIO yaw drift
    """

    SCHEMA_VERSION = 1

    device: np.ndarray
    person_id: np.ndarray
    T_world_vio: np.ndarray
    drift_translation_m_per_sqrt_s: float
    drift_yaw_deg_per_sqrt_s: float


@dataclasses.dataclass(frozen=True)
class GTDevicePoses(Product):
    """One row per (device, frame).

    Columns (N = devices x frames):
        device          (N,) str
        frame           (N,) int
        timestamp_s     (N,) f8       time of the frame
        T_world_device  (N, 4, 4) f8  true Aria device pose (device frame = camera-slam-left, as MPS)
        T_world_head    (N, 4, 4) f8  true head pose of the wearer (people simulator's head frame)
        T_drift         (N, 4, 4) f8  the VIO drift at this frame: the written VIO pose is
                                      ``T_vio_device = T_drift @ inv(T_world_vio) @ T_world_device``
    """

    SCHEMA_VERSION = 1

    device: np.ndarray
    frame: np.ndarray
    timestamp_s: np.ndarray
    T_world_device: np.ndarray
    T_world_head: np.ndarray
    T_drift: np.ndarray


# --------------------------------------------------------------------------- persons


@dataclasses.dataclass(frozen=True)
class GTPersons(Product):
    """One row per person (P persons).

    Columns:
        person_id     (P,) int
        device        (P,) str        the Aria glasses this person wears (``aria01`` = person 0)
        height_m      (P,) f8
        phenotype     (P, K) f8       Anny phenotype values, in ``phenotype_keys`` order
        clothing_rgb  (P, 3, 3) u1    rendered albedo of top, bottom, skin (RGB 0..255)
    Attributes:
        phenotype_keys  the K Anny phenotype names
    """

    SCHEMA_VERSION = 1

    person_id: np.ndarray
    device: np.ndarray
    height_m: np.ndarray
    phenotype: np.ndarray
    clothing_rgb: np.ndarray
    phenotype_keys: list

    def phenotype_dict(self, person_id: int) -> dict[str, float]:
        i = int(np.flatnonzero(self.person_id == person_id)[0])
        return {k: float(v) for k, v in zip(self.phenotype_keys, self.phenotype[i])}


@dataclasses.dataclass(frozen=True)
class GTMeshFaces(Product):
    """The body-mesh triangles shared by every person and frame (F rows).

    Columns:
        faces  (F, 3) i4   vertex indices into ``rebuild_vertices(...)[t]`` (V vertices)
    Attributes:
        num_vertices  V
    """

    SCHEMA_VERSION = 1

    faces: np.ndarray
    num_vertices: int


@dataclasses.dataclass(frozen=True)
class GTBodyParams(Product):
    """One row per (person, frame): what ``eh_core.synth.people.rebuild_vertices`` needs.

    Columns (N = persons x frames):
        person_id  (N,) int
        frame      (N,) int
        pose       (N, ...) f4   Anny pose parameters of that frame (shape as the people simulator)
        root       (N, 4, 4) f8  T_world_body root transform
    """

    SCHEMA_VERSION = 1

    person_id: np.ndarray
    frame: np.ndarray
    pose: np.ndarray
    root: np.ndarray


@dataclasses.dataclass(frozen=True)
class GTJoints3D(Product):
    """One row per (person, frame): COCO-17 joints from Anny's keypoint regressor.

    Columns (N = persons x frames):
        person_id  (N,) int
        frame      (N,) int
        joints     (N, 17, 3) f8  world coordinates, metres
    """

    SCHEMA_VERSION = 1

    person_id: np.ndarray
    frame: np.ndarray
    joints: np.ndarray


# --------------------------------------------------------------------------- 2D


@dataclasses.dataclass(frozen=True)
class GTBoxes2D(Product):
    """One row per (view, frame, person) where the person's body projects into the view at all.

    The wearer of an Aria device has no row in that device's own views (as in EgoHumans, the
    camera wearer is not annotated in their own egocentric images).

    Columns (N rows):
        view              (N,) str
        frame             (N,) int
        person_id         (N,) int
        box_visible       (N, 4) f4  ``[x0, y0, x1, y1]`` of the rendered silhouette: the extreme
                                     pixel centres the person covers, +-0.5 (pixel edges); NaN when
                                     no pixel is visible (fully occluded)
        box_full          (N, 4) f4  bounding box of all projected mesh vertices (amodal: ignores
                                     occlusion, not clipped to the image)
        visible_pixels    (N,) i4    pixels of the rendered silhouette
        visible_fraction  (N,) f4    fraction of the person's camera-facing mesh vertices that the
                                     view sees (inside the image and not occluded; depth test):
                                     ~0.9-1 for a person in full view, lower when occluded or
                                     truncated
        truncated         (N,) bool  part of the body is outside the image or the lens' field of view
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    frame: np.ndarray
    person_id: np.ndarray
    box_visible: np.ndarray
    box_full: np.ndarray
    visible_pixels: np.ndarray
    visible_fraction: np.ndarray
    truncated: np.ndarray


@dataclasses.dataclass(frozen=True)
class GTJoints2D(Product):
    """Rows aligned one-to-one with GTBoxes2D: the person's COCO-17 joints in that view.

    Columns (N rows):
        view        (N,) str
        frame       (N,) int
        person_id   (N,) int
        joints      (N, 17, 2) f8  projected pixels; NaN where the lens cannot image the joint
                                   (behind the camera / outside its field of view)
        depth       (N, 17) f4     distance camera centre -> joint (metres)
        in_image    (N, 17) bool   projection lies inside the image rectangle
        visible     (N, 17) bool   in the image and not occluded (depth-buffer test, see
                                   ``joint_depth_tolerance_m``)
    Attributes:
        joint_depth_tolerance_m  a joint is visible when the first surface along its pixel's ray
                                 is no nearer than ``depth - tolerance`` (the joint sits inside
                                 the body, up to about this far beneath the skin)
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    frame: np.ndarray
    person_id: np.ndarray
    joints: np.ndarray
    depth: np.ndarray
    in_image: np.ndarray
    visible: np.ndarray
    joint_depth_tolerance_m: float


# --------------------------------------------------------------------------- the bundle

GT_FILES: dict[str, type[Product]] = {
    "cameras": GTCameras,
    "ego_poses": GTEgoPoses,
    "devices": GTDevices,
    "device_poses": GTDevicePoses,
    "persons": GTPersons,
    "mesh_faces": GTMeshFaces,
    "body_params": GTBodyParams,
    "joints3d": GTJoints3D,
    "boxes2d": GTBoxes2D,
    "joints2d": GTJoints2D,
}


@dataclasses.dataclass(frozen=True)
class GroundTruth:
    """All of ``gt/``, with lookups that assemble the usual arrays."""

    cameras: GTCameras
    ego_poses: GTEgoPoses
    devices: GTDevices
    device_poses: GTDevicePoses
    persons: GTPersons
    mesh_faces: GTMeshFaces
    body_params: GTBodyParams
    joints3d: GTJoints3D
    boxes2d: GTBoxes2D
    joints2d: GTJoints2D

    @property
    def frames(self) -> np.ndarray:
        """(T,) frame indices, ascending."""
        return np.unique(self.joints3d.frame)

    @property
    def person_ids(self) -> np.ndarray:
        """(P,) person ids, ascending."""
        return np.sort(self.persons.person_id)

    def joints3d_array(self) -> np.ndarray:
        """(T, P, 17, 3) world joints, frames and persons ascending (NaN for a missing row)."""
        frames, persons = self.frames, self.person_ids
        out = np.full((len(frames), len(persons), 17, 3), np.nan)
        ti = np.searchsorted(frames, self.joints3d.frame)
        pi = np.searchsorted(persons, self.joints3d.person_id)
        out[ti, pi] = self.joints3d.joints
        return out

    def T_world_cam(self, view: str, frame: int) -> np.ndarray:
        """(4, 4) true camera -> world pose of ``view`` at ``frame``."""
        i = self.cameras.index(view)
        if self.cameras.kind[i] == "exo":
            return self.cameras.T_world_cam[i].copy()
        rows = np.flatnonzero((self.ego_poses.view == view) & (self.ego_poses.frame == frame))
        if rows.size != 1:
            raise KeyError(f"no ground-truth pose for {view!r} at frame {frame}")
        return self.ego_poses.T_world_cam[rows[0]].copy()

    def T_world_vio(self, device: str) -> np.ndarray:
        rows = np.flatnonzero(self.devices.device == device)
        if rows.size != 1:
            raise KeyError(f"device {device!r} not in GTDevices ({self.devices.device.tolist()})")
        return self.devices.T_world_vio[rows[0]].copy()


def write_ground_truth(capture_dir: str | os.PathLike[str], gt: GroundTruth) -> Path:
    """Write every record of ``gt`` into ``capture_dir/gt/`` (one atomic file each)."""
    gt_dir = Path(capture_dir) / "gt"
    for name in GT_FILES:
        write_product_file(gt_dir / f"{name}.parquet", getattr(gt, name))
    return gt_dir


def read_ground_truth(capture_dir: str | os.PathLike[str]) -> GroundTruth:
    """Read ``capture_dir/gt/``; a missing or malformed file raises CaptureFormatError naming it."""
    gt_dir = Path(capture_dir) / "gt"
    if not gt_dir.is_dir():
        raise CaptureFormatError(gt_dir, "no ground truth folder (only synthetic captures have gt/)")
    return GroundTruth(
        **{name: read_product_file(gt_dir / f"{name}.parquet", cls) for name, cls in GT_FILES.items()}
    )
