"""One 3D cylinder per wearer per frame: the person proposal of paper sec. 3 ("BBox, Identity
Association").

As in the official EgoHumans code (``egohumans/lib/datasets/aria_human.py``,
``AriaHuman.get_cylinder_mesh``): the wearer's head is the Aria device location (midpoint of the
two SLAM camera centres, ``eh_core.camera_poses.device_head_positions``); the cylinder stands on
the ground plane below it (the head projected onto the plane), its axis along the plane normal,
its height ``1.1 x`` the head-to-ground distance (the official ``padding=1.1``) and its radius
0.3 m (the official ``cfg.BBOX.ROI_CYLINDER_RADIUS``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.camera_poses import CameraPoses, device_head_positions
from eh_core.products import Product

DEFAULT_RADIUS_M = 0.3  # official cfg.BBOX.ROI_CYLINDER_RADIUS
DEFAULT_HEIGHT_FACTOR = 1.1  # official get_cylinder_mesh(padding=1.1)


@dataclasses.dataclass(frozen=True)
class CylinderSettings:
    radius_m: float = DEFAULT_RADIUS_M
    height_factor: float = DEFAULT_HEIGHT_FACTOR


@dataclasses.dataclass(frozen=True)
class Cylinders(Product):
    """One row per (person, frame) (N rows), world frame of the CameraPoses (metres, z up).

    Columns:
        person         (N,) int      person id (= the wearer id of the device)
        device         (N,) str      the Aria device the person wears
        frame          (N,) int
        center_bottom  (N, 3) f8     centre of the bottom disc (on the ground plane)
        axis           (N, 3) f8     unit axis, bottom -> top (the ground normal, up)
        radius         (N,) f8       metres
        height         (N,) f8       metres (height_factor x head-to-ground distance)
        head           (N, 3) f8     the head (device) position the cylinder was built from
    Attributes:
        radius_m, height_factor   the settings used
        source                    the CameraPoses source (``sfm``, ``gt``, ...)
    """

    SCHEMA_VERSION = 1

    person: np.ndarray
    device: np.ndarray
    frame: np.ndarray
    center_bottom: np.ndarray
    axis: np.ndarray
    radius: np.ndarray
    height: np.ndarray
    head: np.ndarray
    radius_m: float
    height_factor: float
    source: str

    def at_frame(self, frame: int) -> np.ndarray:
        """(K,) row indices of ``frame``."""
        return np.flatnonzero(self.frame == frame)

    @property
    def top_center(self) -> np.ndarray:
        """(N, 3) centre of the top disc."""
        return self.center_bottom + self.axis * self.height[:, None]


def compute_cylinders(poses: CameraPoses, wearers: dict[str, int],
                      settings: CylinderSettings | None = None) -> Cylinders:
    """Cylinders for every wearer (``device -> person id``) at every frame the device has a pose.

    Raises ValueError naming the device when its head is on or below the ground plane (a wrong
    plane or wrong poses, never a person).
    """
    settings = settings or CylinderSettings()
    normal, offset = poses.ground_plane
    norm = np.linalg.norm(normal)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"CameraPoses: ground normal {poses.ground_normal} is not a direction")
    normal, offset = normal / norm, offset / norm
    cols: dict[str, list] = {k: [] for k in ("person", "device", "frame", "head")}
    for device in sorted(wearers):
        frames, heads = device_head_positions(poses, device)
        cols["person"].append(np.full(len(frames), int(wearers[device]), dtype=np.int64))
        cols["device"].append(np.full(len(frames), device, dtype=object))
        cols["frame"].append(frames.astype(np.int64))
        cols["head"].append(heads)
    head = np.concatenate(cols["head"]).reshape(-1, 3) if cols["head"] else np.zeros((0, 3))
    device = np.concatenate(cols["device"]).astype(str) if cols["device"] else np.zeros(0, str)
    distance = head @ normal + offset  # (N,) signed head-to-ground distance
    bad = ~(distance > 0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"cylinders: head of {device[i]} is {distance[i]:.3f} m from the ground plane (not above "
            f"it) at frame {int(np.concatenate(cols['frame'])[i])}; check camera_poses' ground plane"
        )
    n = len(head)
    return Cylinders(
        person=np.concatenate(cols["person"]) if n else np.zeros(0, np.int64),
        device=device,
        frame=np.concatenate(cols["frame"]) if n else np.zeros(0, np.int64),
        center_bottom=head - distance[:, None] * normal,
        axis=np.tile(normal, (n, 1)),
        radius=np.full(n, float(settings.radius_m)),
        height=settings.height_factor * distance,
        head=head,
        radius_m=float(settings.radius_m),
        height_factor=float(settings.height_factor),
        source=poses.source,
    )


def cylinder_samples(center_bottom: np.ndarray, axis: np.ndarray, radius: np.ndarray, height: np.ndarray,
                     around: int = 24, levels: int = 9, interior: bool = False) -> np.ndarray:
    """(K, S, 3) points on the surface of K cylinders (side wall at ``levels`` heights x
    ``around`` angles, plus both discs' rims and centres), or with ``interior`` the same pattern
    at half and zero radius (points inside, for views that see little of the surface)."""
    center_bottom = np.asarray(center_bottom, np.float64).reshape(-1, 3)
    axis = np.asarray(axis, np.float64).reshape(-1, 3)
    radius = np.asarray(radius, np.float64).reshape(-1)
    height = np.asarray(height, np.float64).reshape(-1)
    # two unit vectors orthogonal to each axis
    helper = np.where(np.abs(axis[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    angles = np.linspace(0, 2 * np.pi, around, endpoint=False)
    fractions = np.linspace(0, 1, levels)
    radial_scales = np.array([0.5, 0.0]) if interior else np.array([1.0])
    ring = np.cos(angles)[None, :, None] * u[:, None] + np.sin(angles)[None, :, None] * v[:, None]  # (K, A, 3)
    points = []
    for scale in radial_scales:
        wall = (center_bottom[:, None, None] + fractions[None, :, None, None] * height[:, None, None, None]
                * axis[:, None, None] + scale * radius[:, None, None, None] * ring[:, None])
        points.append(wall.reshape(len(axis), -1, 3))
    top = center_bottom + axis * height[:, None]
    points += [center_bottom[:, None], top[:, None]]
    return np.concatenate(points, axis=1)
