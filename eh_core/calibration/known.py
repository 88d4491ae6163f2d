"""Camera poses of an exo-only capture from its known calibration (no Aria device, so no VIO).

Without wearers there is no VIO to give the world its scale and gravity, and the static cameras
cannot be solved metrically from their images alone. A capture that ships its exo calibration
(``colmap/workplace``: every exo camera's lens and ``cam_from_world``; e.g. one written by
``eh import pose2sim`` from a marker-based Qualisys calibration) is taken as it is: its world is
the calibration's, which must be metric and z up with the floor at z = 0 (the Qualisys lab
frame is; ``docs/camera-poses.md``, "Exo-only captures"). Nothing is re-estimated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from eh_core.calibration.settings import CameraPosesError
from eh_core.calibration.sfm import image_group
from eh_core.camera_poses import MAX_PARAMS, STATIC_FRAME, CameraPoses
from eh_core.cameras.transforms import invert_rigid, mean_pose
from eh_core.capture import ClipManifest, read_colmap_text

SOURCE = "known_calibration"


def known_camera_poses(manifest: ClipManifest, workplace: str | Path | None = None) -> CameraPoses:
    """One static row per exo camera from ``colmap/workplace`` (or ``workplace``): its lens and
    ``T_world_cam`` (the mean pose when the workplace lists several images of the camera).
    ``source = "known_calibration"``, ground z = 0, no devices, reprojection error NaN (no SfM
    points to measure it on). Raises CameraPosesError naming the folder when the capture has no
    workplace or an exo camera is missing from it; CaptureFormatError for a malformed model."""
    root = Path(manifest.root)
    folder = Path(workplace) if workplace else root / "colmap" / "workplace"
    if not (folder / "images.txt").is_file():
        raise CameraPosesError(f"{root}: no Aria device (no VIO to fix the world) and no known exo calibration "
                               f"({folder} is not a COLMAP text model)")
    model = read_colmap_text(folder)
    by_group: dict[str, list] = {}
    for image in model.images.values():
        by_group.setdefault(image_group(image.name), []).append(image)
    missing = [c for c in manifest.exo_cameras if c not in by_group]
    if missing:
        raise CameraPosesError(f"{folder}: exo camera(s) {', '.join(missing)} have no pose in the known calibration")
    views, models, widths, heights, params, poses = [], [], [], [], [], []
    for cam in manifest.exo_cameras:
        images = by_group[cam]
        lens = model.cameras[images[0].camera_id].lens
        views.append(cam), models.append(lens.model), widths.append(lens.width), heights.append(lens.height)
        params.append(lens.padded())
        poses.append(mean_pose(invert_rigid(np.stack([im.T_cam_world for im in images]))))
    return CameraPoses(
        view=np.array(views, dtype=str),
        frame=np.full(len(views), STATIC_FRAME, dtype=np.int64),
        model=np.array(models, dtype=str),
        width=np.asarray(widths, dtype=np.int64),
        height=np.asarray(heights, dtype=np.int64),
        params=np.asarray(params, dtype=np.float64).reshape(-1, MAX_PARAMS),
        T_world_cam=np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4),
        ground_normal=[0.0, 0.0, 1.0],
        ground_offset=0.0,
        source=SOURCE,
        devices={},
        exo_reprojection_error_px=float("nan"),
    )
