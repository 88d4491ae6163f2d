"""Ego (Aria) RGB frames localized, each on its own, against an exo SfM model.

Why not incremental mapping: 256 px fisheye RGB frames share too few verified matches with each
other and with the exo images for COLMAP's mapper to register them (docs/camera-poses.md). Here
every frame is localized against the model's 3D points; ``device_alignment`` then ties all
frames of a device together through their VIO poses, and ``rig_ba`` adjusts everything at once.

1. ``model_descriptors``: per 3D point, the SIFT descriptors of every observation in the
   registered images (read from the pycolmap database the model was built from).
2. ``extract_frame_features``: SIFT of the ego frames with the same COLMAP extractor, into a
   database of their own (same descriptor normalization and pixel convention as the model).
3. ``match_to_model``: nearest descriptor per keypoint, ratio test against the nearest
   descriptor of a *different* 3D point (several descriptors of one point must not fail it).
4. ``localize_frames``: ``pycolmap.estimate_and_refine_absolute_pose`` (LO-RANSAC + refinement)
   with the frame's known, fixed lens; frames with ``min_inliers`` inliers count as registered.

Pixel convention: keypoints and lenses here are COLMAP's (pixel centre at +0.5).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pycolmap

from eh_core.calibration.colmap_db import FrameFeatures, colmap_log, read_features, stage_images
from eh_core.progress import track
from eh_core.calibration.sfm import image_group
from eh_core.cameras.colmap_lens import ColmapLens


class EgoRegistrationError(RuntimeError):
    """Ego frames could not be localized or aligned (names the device / frames and the cause)."""


@dataclasses.dataclass(frozen=True)
class LocalizationSettings:
    """Settings of ego-frame localization; each field says where its default comes from."""

    max_num_features: int = 8192
    """SIFT per frame (COLMAP default)."""
    first_octave: int = -1
    """Upsample once (COLMAP default; needed on 256 px frames)."""
    peak_threshold: float = 0.02 / 3
    """SIFT DoG peak threshold (COLMAP default)."""
    num_threads: int = 2
    """The project's shared 2-core machines."""
    ratio: float = 0.8
    """Lowe's ratio test (COLMAP's matcher default max_ratio 0.8)."""
    max_error_px: float = 6.0
    """PnP RANSAC gate at 256 px (COLMAP's 12 px is for ~1-3 Mpx photos)."""
    min_inliers: int = 15
    """PnP inliers for a frame to count as registered (this project)."""
    min_inlier_ratio: float = 0.2
    """PnP inliers / matches (this project)."""
    refine_gate_px: float = 4.0
    """Matches within this of the refined projection enter the joint fit."""
    refine_loss_scale_px: float = 1.5
    """Soft-L1 scale of the joint fit (a few keypoint sigmas)."""
    refine_rounds: int = 2
    """Gate -> fit rounds of the joint fit."""
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class ModelDescriptors:
    """Descriptors of a model's 3D points.

    xyz          (N, 3) points (model frame)
    point_ids    (N,) their COLMAP ids
    descriptors  (M, 128) float32 SIFT descriptors (COLMAP's uint8 scale), M >= N
    point_index  (M,) row of ``xyz`` each descriptor belongs to
    """

    xyz: np.ndarray
    point_ids: np.ndarray
    descriptors: np.ndarray
    point_index: np.ndarray


@dataclasses.dataclass(frozen=True)
class FrameLocalization:
    """One frame against the model.

    points2D    (K, 2) matched keypoints (COLMAP pixels)
    points3D    (K, 3) their model points
    T_cam_model (4, 4) PnP pose, or None when PnP failed / had too few inliers
    inliers     (K,) bool PnP inliers (all False without a pose)
    point_rows  (K,) rows of ``points3D`` in the model's point array (set by ``localize_frames``)
    """

    name: str
    points2D: np.ndarray
    points3D: np.ndarray
    T_cam_model: np.ndarray | None
    inliers: np.ndarray
    point_rows: np.ndarray | None = None  # (K,) rows of the model's points (ModelDescriptors.xyz)

    @property
    def num_matches(self) -> int:
        return len(self.points2D)

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())


# --------------------------------------------------------------------------- features
def model_descriptors(database: Path, model_dir: Path, groups: Sequence[str] | None = None) -> ModelDescriptors:
    """Descriptors of every 3D point of the model in ``model_dir`` (COLMAP binary), read from the
    ``database`` it was built from; only observations in images of ``groups`` (None: all)."""
    rec = pycolmap.Reconstruction(str(model_dir))
    ids = np.array(sorted(rec.points3D), dtype=np.int64)
    if ids.size == 0:
        raise EgoRegistrationError(f"{model_dir}: the model has no 3D points to localize against")
    row_of = {int(p): i for i, p in enumerate(ids)}
    xyz = np.array([rec.points3D[int(p)].xyz for p in ids], dtype=np.float64)
    descriptors, point_index, seen = [], [], set()
    db = pycolmap.Database.open(str(database))
    try:
        for image_id in sorted(rec.reg_image_ids()):
            image = rec.image(image_id)
            group = image_group(image.name)
            if groups is not None and group not in groups:
                continue
            desc = np.asarray(db.read_descriptors(image_id).data)
            # One descriptor per (point, camera): a static camera's frames repeat the background's.
            pairs = []
            for k, p in enumerate(image.points2D):
                if p.has_point3D() and (p.point3D_id, group) not in seen:
                    seen.add((p.point3D_id, group))
                    pairs.append((k, row_of[p.point3D_id]))
            if not pairs:
                continue
            keys, rows = np.array(pairs, dtype=np.int64).T
            descriptors.append(desc[keys].astype(np.float32))
            point_index.append(rows)
    finally:
        db.close()
    if not descriptors:
        raise EgoRegistrationError(f"{model_dir}: no observation of a 3D point in images of {groups}")
    return ModelDescriptors(xyz, ids, np.concatenate(descriptors), np.concatenate(point_index))


def extract_frame_features(images: Mapping[str, Path], lens: Mapping[str, ColmapLens], work_dir: Path,
                           config: LocalizationSettings = LocalizationSettings()) -> dict[str, FrameFeatures]:
    """SIFT of ``images`` (name ``<group>/<file>`` -> file) with COLMAP's extractor, as the model's
    features were extracted; ``lens`` gives each group's lens (only to create the database's
    cameras). Returns name -> FrameFeatures."""
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    stage = stage_images(images, work_dir / "images")
    database = work_dir / "frames.db"
    database.unlink(missing_ok=True)
    options = pycolmap.FeatureExtractionOptions()
    options.num_threads = config.num_threads
    options.sift.max_num_features = config.max_num_features
    options.sift.first_octave = config.first_octave
    options.sift.peak_threshold = config.peak_threshold
    groups: dict[str, list[str]] = {}
    for name in sorted(images):
        groups.setdefault(image_group(name), []).append(name)
    with colmap_log(False):
        for group, names in track(groups.items(), "localization features (devices)", total=len(groups)):
            reader = pycolmap.ImageReaderOptions()
            reader.camera_model = lens[group].model
            reader.camera_params = lens[group].reader_params()
            pycolmap.extract_features(database, stage, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=reader, extraction_options=options, device=pycolmap.Device.cpu)
    return read_features(database, images, images)


# --------------------------------------------------------------------------- matching + PnP
def match_to_model(features: FrameFeatures, model: ModelDescriptors, ratio: float = 0.8,
                   chunk: int = 1024) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, 2) keypoints, (K, 3) model points and (K,) their rows in ``model.xyz`` of the matches that pass the ratio test against
    the nearest descriptor of a *different* 3D point (several observations of one point must not
    fail it); one match per 3D point (the closest keypoint).

    By hand with one BLAS product per chunk of keypoints (squared distances ``|a|^2 + |b|^2 -
    2 a.b``): OpenCV's kNN matcher has no "second-best of another label"; emulating it with
    k = 8 neighbours was 2x slower (20 frames against 10.6k descriptors) and let a keypoint
    pass whose 8 neighbours all belonged to one point without any ratio test.
    """
    query_desc = np.asarray(features.descriptors, dtype=np.float32)
    if len(query_desc) == 0 or len(model.descriptors) == 0:
        return np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, np.int64)
    order = np.argsort(model.point_index, kind="stable")  # each point's descriptors contiguous
    train = np.asarray(model.descriptors, dtype=np.float32)[order]
    point_of = model.point_index[order]
    points, starts, counts = np.unique(point_of, return_index=True, return_counts=True)
    first_of = np.empty(points.max() + 1, dtype=np.int64)
    count_of = np.zeros(points.max() + 1, dtype=np.int64)
    first_of[points], count_of[points] = starts, counts
    train_sq = np.einsum("ij,ij->i", train, train)
    best_point, best_d2, second_d2 = [], [], []
    for start in range(0, len(query_desc), chunk):
        q = query_desc[start:start + chunk]
        # |q|^2 + |t|^2 - 2 q.t, the same operations as written out, with one temporary fewer
        # (2 x is exact): the float32 values are bit-identical.
        d2 = np.add(np.einsum("ij,ij->i", q, q)[:, None], train_sq[None, :])
        gram = q @ train.T
        gram *= 2.0
        d2 -= gram
        del gram
        rows = np.arange(len(q))
        best = np.argmin(d2, axis=1)
        p = point_of[best]
        best_point.append(p)
        best_d2.append(d2[rows, best])
        for j in range(int(counts.max())):  # mask the best point's other observations
            hit = j < count_of[p]
            d2[rows[hit], first_of[p[hit]] + j] = np.inf
        second_d2.append(d2.min(axis=1))
    best_point, best_d2, second_d2 = map(np.concatenate, (best_point, best_d2, second_d2))
    best_d2 = np.maximum(best_d2, 0.0)
    keep = best_d2 < (ratio * ratio) * second_d2  # distance ratio < ratio (inf second: unique point)
    query = np.flatnonzero(keep)
    point = best_point[query]
    if not query.size:
        return np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0, np.int64)
    order = np.lexsort((best_d2[query], point))  # per point, the closest keypoint first
    first = order[np.r_[True, point[order][1:] != point[order][:-1]]]
    return features.keypoints[query[first]], model.xyz[point[first]], point[first].astype(np.int64)


def localize_frame(name: str, points2D: np.ndarray, points3D: np.ndarray, lens: ColmapLens,
                   config: LocalizationSettings = LocalizationSettings()) -> FrameLocalization:
    """PnP (LO-RANSAC + refinement, lens fixed) of one frame's matches; a pose only with at
    least ``config.min_inliers`` inliers and ``config.min_inlier_ratio`` of the matches."""
    none = FrameLocalization(name, points2D, points3D, None, np.zeros(len(points2D), bool))
    if len(points2D) < max(config.min_inliers, 4):
        return none
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.ransac.max_error = config.max_error_px
    estimation.ransac.random_seed = config.seed
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    refinement.refine_focal_length = False
    refinement.refine_extra_params = False
    result = pycolmap.estimate_and_refine_absolute_pose(points2D, points3D, lens.pycolmap_camera(), estimation,
                                                     refinement)
    if result is None:
        return none
    inliers = np.asarray(result["inlier_mask"], dtype=bool)
    if inliers.sum() < config.min_inliers or inliers.mean() < config.min_inlier_ratio:
        return dataclasses.replace(none, inliers=np.zeros(len(points2D), bool))
    T = np.eye(4)
    T[:3, :4] = result["cam_from_world"].matrix()
    return FrameLocalization(name, points2D, points3D, T, inliers)


def localize_frames(features: Mapping[str, FrameFeatures], lenses: Mapping[str, ColmapLens], model: ModelDescriptors,
                    config: LocalizationSettings = LocalizationSettings()) -> dict[str, FrameLocalization]:
    """Every frame of ``features`` against ``model``; ``lenses`` maps frame name -> lens."""
    out = {}
    with colmap_log(False):  # the refinement's Ceres step rejections: through logging, counted
        for name, f in track(features.items(), "localization (frames)", total=len(features)):
            points2D, points3D, rows = match_to_model(f, model, config.ratio)
            out[name] = dataclasses.replace(localize_frame(name, points2D, points3D, lenses[name], config),
                                            point_rows=rows)
    return out
