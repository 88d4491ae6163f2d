"""Reconstruct: the exo SfM model (pycolmap, or a solved ``colmap/workplace``), with every RGB
frame localized against it and, for the rig BA, the exo observations and all frames' features.

Image names are ``<group>/<file>``: ``cam01/00001.jpg``, ``aria01/rgb/00001.jpg``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path, PurePosixPath

import numpy as np
import pycolmap

from eh_core.calibration.colmap_db import read_features
from eh_core.calibration.localization import extract_frame_features, localize_frames, model_descriptors
from eh_core.calibration.settings import SFM_SCRATCH_PREFIX, CameraPosesSettings, localization_config
from eh_core.calibration.sfm import SfmSettings, image_group, run_sfm
from eh_core.calibration.vio import view_row
from eh_core.scratch import scratch_dir
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.capture import CaptureFormatError, ClipManifest, read_colmap_text, read_exo_intrinsics
from eh_core.capture.colmap_images import classify_images


@dataclasses.dataclass(frozen=True)
class Reconstruction:
    """An SfM model reduced to what alignment needs (from pycolmap or colmap/workplace)."""

    T_cam_world: dict  # image name -> (4, 4)
    cameras: dict  # group -> ColmapLens
    points3D: np.ndarray  # (N, 3)
    mean_reprojection_error: float
    unregistered: list
    localizations: dict | None = None  # RGB image name -> localization.FrameLocalization
    observations: dict | None = None  # exo group -> ((K,) rows of points3D, (K, 2) COLMAP pixels), frames pooled
    frame_features: dict | None = None  # ba_ring_points: image name (exo and RGB) -> colmap_db.FrameFeatures


def frame_name(frame: int) -> str:
    """The image file of a frame (``%05d.jpg``)."""
    return f"{int(frame):05d}.jpg"


def evenly(frames: np.ndarray, count: int) -> np.ndarray:
    """``count`` frames spread evenly over ``frames`` (all when there are fewer)."""
    if count >= len(frames):
        return frames
    return frames[np.unique(np.round(np.linspace(0, len(frames) - 1, count)).astype(int))]


def calibration_rows(frames: np.ndarray, budget: int, offsets) -> np.ndarray:
    """Rows of ``frames`` (T,) that calibrate a device: all when ``budget`` is 0 or covers them;
    else ``budget // (1 + len(offsets))`` anchor frames spread evenly over the clip, each with the
    frames ``offsets`` after it, so the floor points' frame pairs (``FloorPointsSettings.frame_offsets``)
    exist among the chosen frames. Returns (K,) ascending row indices, K <= ``budget``."""
    frames = np.asarray(frames, dtype=np.int64)
    if budget <= 0 or len(frames) <= budget:
        return np.arange(len(frames))
    offsets = sorted({int(o) for o in offsets if int(o) > 0})
    row_of = {int(f): i for i, f in enumerate(frames)}
    reach = max(offsets, default=0)
    starts = frames[frames <= frames[-1] - reach] if reach < frames[-1] - frames[0] else frames[:1]
    anchors = evenly(starts, max(budget // (1 + len(offsets)), 1))
    rows = {row_of[int(a) + o] for a in anchors for o in [0, *offsets] if int(a) + o in row_of}
    return np.array(sorted(rows), dtype=np.int64)


def sfm_inputs(root: Path, manifest: ClipManifest, ego: dict, config: CameraPosesSettings, with_ego: bool = True):
    """Image files and known lenses for SfM: exo frames (one COLMAP camera per exo camera,
    ``intrinsics.json`` held fixed) and, unless the RGB frames are localized instead
    (``localize_ego`` without ``ego_in_sfm``), a subsample of each device's RGB frames.
    Returns (images, cameras, ego_images: device -> RGB frames given to SfM)."""
    frames = np.asarray(manifest.frames, dtype=np.int64)
    images, cameras, ego_images = {}, {}, {}
    for cam in manifest.exo_cameras:
        image_dir = root / str(manifest.image_dir[view_row(manifest, cam)])
        for f in evenly(frames, config.exo_frames_per_camera):
            images[f"{cam}/{frame_name(f)}"] = image_dir / frame_name(f)
        intrinsics = root / "exo" / cam / "intrinsics.json"
        if intrinsics.is_file():  # without it SfM self-calibrates (SfmSettings.default_camera_model)
            c = read_exo_intrinsics(intrinsics)
            cameras[cam] = ColmapLens(c.model, c.width, c.height, np.asarray(c.params, dtype=np.float64))
    for device, track in ego.items():
        view = f"{device}/rgb"
        image_dir = root / str(manifest.image_dir[view_row(manifest, view)])
        chosen = evenly(frames[:: config.ego_frame_step], config.ego_max_frames_per_device)
        ego_images[device] = [int(f) for f in chosen]
        if not with_ego:
            continue
        for f in chosen:
            images[f"{view}/{frame_name(f)}"] = image_dir / frame_name(f)
        lens = track.lenses["rgb"][0]
        cameras[view] = ColmapLens(lens.model, lens.width, lens.height, lens.finite_params)
    return images, cameras, ego_images


def ego_frames(root: Path, manifest: ClipManifest, ego: dict) -> dict:
    """Every RGB frame of every device: image name -> (file, lens, device, row in the VIO track)."""
    out = {}
    for device, track in ego.items():
        view = f"{device}/rgb"
        image_dir = root / str(manifest.image_dir[view_row(manifest, view)])
        for i, f in enumerate(track.frames):
            out[f"{view}/{frame_name(f)}"] = (image_dir / frame_name(f), track.lenses["rgb"][i], device, i)
    return out


def reconstruct(images, cameras, config: CameraPosesSettings, ego_frames: dict | None = None,
                lap=lambda stage: None) -> Reconstruction:
    """SfM; with ``ego_frames`` (:func:`ego_frames`) also localizes each of them against the exo
    part of the model while its database is at hand (``Reconstruction.localizations``)."""
    sfm_config = SfmSettings(num_threads=config.sfm_num_threads, max_num_features=config.sfm_max_num_features,
                           first_octave=config.sfm_first_octave, max_image_size=config.sfm_max_image_size,
                           matcher=config.sfm_matcher, seed=config.sfm_seed,
                           peak_threshold=config.sfm_peak_threshold, guided_matching=config.sfm_guided_matching)

    def solve(work: Path) -> Reconstruction:
        result = run_sfm(images, cameras, work, refine_intrinsics=config.refine_intrinsics, config=sfm_config)
        localizations = observations = frame_features = None
        if ego_frames is not None:
            lap("sfm")
            # Every registered image's observations (exo, and RGB frames when ego_in_sfm).
            model = model_descriptors(work / "database.db", result.model_dir)
            loc_config = localization_config(config)
            group_lens = {image_group(n): lens for n, (_, lens, _, _) in ego_frames.items()}
            features = extract_frame_features({n: v[0] for n, v in ego_frames.items()}, group_lens,
                                              work / "ego", loc_config)
            localizations = localize_frames(features, {n: v[1] for n, v in ego_frames.items()}, model, loc_config)
            if not np.array_equal(model.point_ids, result.point3D_ids):
                raise AssertionError("model_descriptors and run_sfm disagree on the point order")
            observations = exo_observations(result.model_dir, model.point_ids, config.ba_merge_exo_frames)
            if config.ba_ring_points:
                frame_features = {**read_features(work / "database.db", sorted(result.images)), **features}
        return Reconstruction(
            T_cam_world={n: im.T_cam_world for n, im in result.images.items()},
            cameras={g: c.lens for g, c in result.cameras.items()},
            points3D=result.points3D,
            mean_reprojection_error=result.mean_reprojection_error,
            unregistered=list(result.unregistered),
            localizations=localizations,
            observations=observations,
            frame_features=frame_features,
        )

    if config.work_dir is not None:
        return solve(Path(config.work_dir))
    with scratch_dir(config.scratch_root, SFM_SCRATCH_PREFIX) as work:
        return solve(work)


def read_workplace(folder: Path, images: dict, settings: dict | None = None) -> Reconstruction:
    """A solved ``colmap/workplace`` (text model) as a reconstruction, image names as in SfM.

    Aria and exo images are told apart as the official code does
    (``eh_core.capture.colmap_images``). ``settings``: the manifest's ``sequence_config``;
    ``manual_exo_cameras`` take their pose from ``camNN.npy`` (COLMAP world -> camera, official
    ``ExoCamera.__init__``), ``manual_intrinsics`` borrow the lens of another camera."""
    settings = settings or {}
    model = read_colmap_text(folder)
    roles = classify_images(model)
    T, cameras = {}, {}
    for image_id, im in model.images.items():
        role = roles[image_id]
        if role.kind == "unknown":
            continue
        T[role.name] = im.T_cam_world
        cameras.setdefault(image_group(role.name), model.cameras[im.camera_id].lens)
    first = min((int(PurePosixPath(n).stem) for n in images if PurePosixPath(n).stem.isdigit()), default=1)
    for cam in settings.get("manual_exo_cameras", ()):
        path = Path(folder) / f"{cam}.npy"
        for name in [n for n in T if image_group(n) == cam]:
            del T[name]  # the manual pose replaces the model's
        T[f"{cam}/{frame_name(first)}"] = read_manual_pose(path)
    for cam, donor in settings.get("manual_intrinsics", {}).items():
        if donor not in cameras:
            raise CaptureFormatError(Path(folder) / "cameras.txt", f"{cam} borrows the intrinsics of {donor} "
                                     "(CALIBRATION.MANUAL_INTRINSICS_FROM_EXO_CAMERAS), which has no image here")
        cameras[cam] = cameras[donor]
    missing_lens = sorted({image_group(n) for n in T} - set(cameras))
    if missing_lens:
        raise CaptureFormatError(Path(folder), f"no intrinsics for {missing_lens[0]}: it has no image in the model; "
                                 "name a donor in CALIBRATION.MANUAL_INTRINSICS_OF/FROM_EXO_CAMERAS")
    points = np.array([p.xyz for p in model.points3D.values()], dtype=np.float64).reshape(-1, 3)
    errors = np.array([p.error for p in model.points3D.values()], dtype=np.float64)
    return Reconstruction(T, cameras, points, float(errors.mean()) if errors.size else float("nan"),
                           sorted(set(images) - set(T)))


def read_manual_pose(path: Path) -> np.ndarray:
    """``colmap/workplace/camNN.npy``: (4, 4) or (3, 4) ``[R | t]`` COLMAP world -> camera (the
    official code keeps ``[:3, :]``) -> (4, 4). CaptureFormatError naming the file otherwise."""
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise CaptureFormatError(path, f"not a numpy array file: {exc}") from None
    if array.shape not in ((4, 4), (3, 4)) or not np.all(np.isfinite(array)):
        raise CaptureFormatError(path, f"expected a finite (4, 4) or (3, 4) [R | t], got shape {array.shape}")
    T = np.eye(4)
    T[:3, :] = array[:3, :]
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) <= 0:
        raise CaptureFormatError(path, "the 3x3 block is not a rotation")
    return T


def exo_observations(model_dir: Path, point_ids: np.ndarray, merge_frames: bool = False) -> dict:
    """Exo group -> ((K,) rows into ``point_ids``, (K, 2) COLMAP pixels), all frames of a group.

    ``merge_frames``: one observation per (group, point), the median of its frames' keypoints. A
    static camera's frames see the static scene in the same pixels, with the same keypoint error:
    counted once per frame, they would weigh as independent measurements that they are not."""
    rec = pycolmap.Reconstruction(str(model_dir))
    row_of = {int(p): i for i, p in enumerate(point_ids)}
    out: dict = {}
    for image_id in sorted(rec.reg_image_ids()):
        image = rec.image(image_id)
        pts = [(row_of[p.point3D_id], *p.xy) for p in image.points2D if p.has_point3D()]
        if pts:
            a = np.array(pts, dtype=np.float64)
            rows, uv = out.get(image_group(image.name), (np.zeros(0, np.int64), np.zeros((0, 2))))
            out[image_group(image.name)] = (np.r_[rows, a[:, 0].astype(np.int64)], np.r_[uv, a[:, 1:]])
    if merge_frames:
        for group, (rows, uv) in out.items():
            unique, inverse = np.unique(rows, return_inverse=True)
            merged = np.array([np.median(uv[inverse == k], axis=0) for k in range(len(unique))]).reshape(-1, 2)
            out[group] = (unique, merged)
    return out
