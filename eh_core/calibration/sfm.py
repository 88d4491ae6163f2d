"""Structure from motion over a set of images with pycolmap (SIFT, matching, incremental mapping).

The wrapper takes cameras as COLMAP model names and parameters (``"OPENCV_FISHEYE"``,
``[fx, fy, cx, cy, k1..k4]``), so it does not depend on the project's camera classes. The
parameters are in COLMAP's pixel convention (principal point +0.5 from the project's), as
``eh_core.cameras.camera_to_colmap`` gives them; Aria RGB frames are
``RAD_TAN_THIN_PRISM_FISHEYE`` (16 parameters, fx = fy).

Images are named ``"<group>/<file>"`` (e.g. ``"cam01/00001.jpg"``, ``"aria01/rgb/00001.jpg"``).
All images of one group (one physical camera) share one COLMAP camera; an image at the top level
(no folder in its name) is a group of its own, as for a set of internet photos. A group whose
intrinsics are known (``cameras``) gets them as given, and they stay fixed unless
``refine_intrinsics``; every other group gets the default model (SIMPLE_RADIAL, focal length from
EXIF or 1.2 x the larger image side, as COLMAP does) and is refined by bundle adjustment.

Poses come back as ``T_cam_world`` (OpenCV camera frame, COLMAP's ``cam_from_world``); the world
is the reconstruction's own (arbitrary scale, gauge, no gravity): ``eh_core.calibration.alignment`` puts it in
metres with z up.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path, PurePosixPath

import numpy as np
import pycolmap
from scipy.spatial.transform import Rotation

from eh_core.calibration.colmap_db import SfmError, colmap_log, stage_images
from eh_core.cameras.colmap_lens import ColmapLens
from eh_core.cameras.transforms import WorldToCamera
from eh_core.progress import counter, track

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")



@dataclasses.dataclass(frozen=True)
class SfmSettings:
    """Settings of :func:`run_sfm`. Defaults are COLMAP's own unless the comment says otherwise."""

    num_threads: int = 1
    """CPU threads of extraction, matching and mapping. 1: deterministic. With 2, the images'
    database ids follow the extraction threads' finishing order, verification RANSAC runs in
    varying pair order and the mapper is not deterministic: the same images gave poses up to
    0.024 (SfM units) apart, 1156-1158 points (docs/camera-poses.md, "Determinism")."""
    max_num_features: int = 8192
    """SIFT features kept per image (COLMAP default 8192)."""
    first_octave: int = -1
    """SIFT first octave; -1 upsamples the image once (COLMAP default; needed on ~1000 px photos)."""
    peak_threshold: float = 0.02 / 3
    """SIFT DoG peak threshold (COLMAP default 0.02 / octave_resolution); lower keeps weaker blobs."""
    max_image_size: int = 3200
    """Images are downscaled to this longest side for SIFT (COLMAP default 3200)."""
    matcher: str = "exhaustive"
    """``"exhaustive"`` (all pairs; a few hundred images) or ``"sequential"`` (video order)."""
    sequential_overlap: int = 10
    """Neighbours matched per image by the sequential matcher (COLMAP default 10)."""
    default_camera_model: str = "SIMPLE_RADIAL"
    """Model of cameras with unknown intrinsics (COLMAP default)."""
    guided_matching: bool = False
    """Re-match each verified pair under its two-view geometry (COLMAP default off)."""
    min_num_matches: int = 15
    """Verified matches for an image pair to enter the mapper (COLMAP default 15)."""
    seed: int = 0
    """Seed of COLMAP's RANSAC and mapper, for repeatable runs."""
    verbose: bool = False
    """Show COLMAP's INFO log (otherwise warnings and errors only)."""


@dataclasses.dataclass(frozen=True)
class SfmCamera:
    """One physical camera of the reconstruction (a group of images)."""

    group: str
    model: str
    width: int
    height: int
    params: np.ndarray
    """(K,) COLMAP parameter vector of ``model``, after mapping."""
    fixed: bool
    """Whether the intrinsics were held at the given values."""

    @property
    def lens(self) -> ColmapLens:
        return ColmapLens(self.model, self.width, self.height, self.params)


@dataclasses.dataclass(frozen=True)
class RegisteredImage(WorldToCamera):
    """One image with a pose in the reconstruction (``R``, ``t``: WorldToCamera)."""

    name: str
    group: str
    camera_id: int
    T_cam_world: np.ndarray
    """(4, 4) world -> OpenCV camera."""
    num_points3D: int
    """How many of its keypoints observe a triangulated point."""

    @property
    def qvec(self) -> np.ndarray:
        """(4,) COLMAP quaternion ``[w, x, y, z]`` of ``R``."""
        x, y, z, w = Rotation.from_matrix(self.R).as_quat()
        return np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in the world, ``-R^T t``."""
        return -self.R.T @ self.t


@dataclasses.dataclass(frozen=True)
class SfmResult:
    """The largest model pycolmap reconstructed.

    ``points3D`` (N, 3) with their COLMAP ids ``point3D_ids`` (N,) (as in ``model_dir``),
    ``point_errors`` (N,) mean reprojection error of each point (px),
    ``track_lengths`` (N,) images observing each point, ``point_colors`` (N, 3) uint8 RGB.
    ``unregistered`` lists every input image without a pose in this model (also those in
    smaller, disconnected models: their frame is unrelated). ``model_dir`` holds the model in
    COLMAP binary format.
    """

    images: dict[str, RegisteredImage]
    cameras: dict[str, SfmCamera]
    points3D: np.ndarray
    point3D_ids: np.ndarray
    point_errors: np.ndarray
    track_lengths: np.ndarray
    point_colors: np.ndarray
    mean_reprojection_error: float
    unregistered: list[str]
    num_input_images: int
    num_models: int
    model_dir: Path

    @property
    def num_registered(self) -> int:
        return len(self.images)

    def centres(self, names: Iterable[str]) -> np.ndarray:
        """(N, 3) camera centres of the named registered images."""
        return np.array([self.images[n].centre for n in names]).reshape(-1, 3)


def image_group(name: str) -> str:
    """The camera group of an image name: its folder, or the name itself at the top level."""
    parent = str(PurePosixPath(name).parent)
    return name if parent == "." else parent


def collect_images(image_dir: Path) -> dict[str, Path]:
    """Every image under ``image_dir`` (recursively), keyed by its POSIX path relative to it."""
    image_dir = Path(image_dir)
    if not image_dir.is_dir():
        raise SfmError(f"{image_dir}: image folder does not exist")
    found = {
        p.relative_to(image_dir).as_posix(): p
        for p in sorted(image_dir.rglob("*"))
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    }
    if not found:
        raise SfmError(f"{image_dir}: no images ({', '.join(IMAGE_SUFFIXES)}) found")
    return found


def run_sfm(
    image_paths: Mapping[str, Path] | Path,
    cameras: Mapping[str, ColmapLens] | None,
    work_dir: Path,
    refine_intrinsics: bool = False,
    *,
    required: Iterable[str] = (),
    config: SfmSettings = SfmSettings(),
) -> SfmResult:
    """Reconstruct camera poses and sparse points from images.

    Args:
        image_paths: image name (``"<group>/<file>"`` or ``"<file>"``) -> file, or a folder whose
            images (sub-folders = groups) are all used.
        cameras: group -> ColmapLens (or any ``(model, width, height, params)``) of the cameras whose
            intrinsics are known; other groups get ``config.default_camera_model``.
        work_dir: scratch folder (database, staged image links, ``model/``); reused runs start
            from an empty database.
        refine_intrinsics: let bundle adjustment refine the given intrinsics too.
        required: image names or groups that must be registered; a :class:`SfmError` names
            those that are not.
        config: extraction, matching and mapping settings.

    Raises:
        SfmError: bad input (unknown group, wrong parameter count, image size differs from the
            given camera, unreadable image), no model at all, or a ``required`` image/group
            without a pose.
    """
    images = collect_images(image_paths) if isinstance(image_paths, (str, Path)) else dict(image_paths)
    if not images:
        raise SfmError("run_sfm: no images given")
    _check_names(images)
    _check_config(config)
    groups: dict[str, list[str]] = {}
    for name in sorted(images):
        groups.setdefault(image_group(name), []).append(name)
    known = _check_cameras(cameras or {}, groups)
    required = list(required)
    unknown_required = [r for r in required if r not in images and r not in groups]
    if unknown_required:
        raise SfmError(f"required images/groups not among the inputs: {unknown_required}")

    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    stage = stage_images(images, work_dir / "images")
    database = work_dir / "database.db"
    database.unlink(missing_ok=True)

    with colmap_log(config.verbose):
        pycolmap.set_random_seed(config.seed)
        camera_ids = _extract(database, stage, groups, known, config)
        _match(database, config)
        models = _map(database, stage, work_dir, camera_ids, known, refine_intrinsics, config)
    if not models:
        raise SfmError(
            f"pycolmap built no model from {len(images)} images of cameras "
            f"{_short_list(sorted(groups))} in {work_dir}: too few verified matches between them"
        )
    best = max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))
    result = _result(best, images, camera_ids, known, refine_intrinsics, len(models), work_dir)
    require_registered(result, required)
    return result


def _short_list(items: list[str], limit: int = 8) -> str:
    shown = ", ".join(items[:limit])
    return shown + (f", ... ({len(items)} in all)" if len(items) > limit else "")


# ---------------------------------------------------------------------------------- input checks
def _check_names(images: Mapping[str, Path]) -> None:
    for name in images:
        parts = PurePosixPath(name).parts
        if not parts or name.startswith("/") or "\\" in name or any(p in ("..", ".") for p in parts):
            raise SfmError(f"image name {name!r}: must be a relative POSIX path like 'cam01/00001.jpg'")


def _check_config(config: SfmSettings) -> None:
    if config.matcher not in ("exhaustive", "sequential"):
        raise SfmError(f"SfmSettings.matcher {config.matcher!r}: expected 'exhaustive' or 'sequential'")
    if config.default_camera_model not in pycolmap.CameraModelId.__members__:
        raise SfmError(f"SfmSettings.default_camera_model {config.default_camera_model!r}: unknown")
    if config.num_threads < 1:
        raise SfmError(f"SfmSettings.num_threads must be >= 1, got {config.num_threads}")
    if not config.peak_threshold > 0:
        raise SfmError(f"SfmSettings.peak_threshold must be > 0, got {config.peak_threshold}")


def _check_cameras(cameras: Mapping[str, ColmapLens], groups: dict[str, list[str]]) -> dict:
    known = {}
    for group, spec in cameras.items():
        if group not in groups:
            raise SfmError(f"camera {group!r}: no images of this group among the inputs")
        try:
            model, width, height, params = spec
        except (TypeError, ValueError):
            raise SfmError(f"camera {group!r}: expected (model, width, height, params), got {spec!r}")
        if model not in pycolmap.CameraModelId.__members__ or model == "INVALID":
            raise SfmError(f"camera {group!r}: unknown COLMAP camera model {model!r}")
        params = np.asarray(params, dtype=float).reshape(-1)
        expected = len(pycolmap.Camera.create_from_model_name(0, model, 1.0, 1, 1).params)
        if params.size != expected:
            raise SfmError(f"camera {group!r}: {model} takes {expected} parameters, got {params.size}")
        if not np.all(np.isfinite(params)) or int(width) <= 0 or int(height) <= 0:
            raise SfmError(f"camera {group!r}: non-finite parameters or non-positive size")
        known[group] = (model, int(width), int(height), params)
    return known


# ---------------------------------------------------------------------------------- pipeline
def _extract(database: Path, stage: Path, groups, known, config: SfmSettings) -> dict[str, int]:
    """SIFT per group, one shared camera per group; returns group -> COLMAP camera id."""
    options = pycolmap.FeatureExtractionOptions()
    options.num_threads = config.num_threads
    options.max_image_size = config.max_image_size
    options.sift.max_num_features = config.max_num_features
    options.sift.first_octave = config.first_octave
    options.sift.peak_threshold = config.peak_threshold
    camera_ids = {}
    for group, names in track(groups.items(), "SfM features (cameras)", total=len(groups)):
        reader = pycolmap.ImageReaderOptions()
        if group in known:
            model, _, _, params = known[group]
            reader.camera_model = model
            reader.camera_params = ",".join(repr(float(v)) for v in params)
        else:
            reader.camera_model = config.default_camera_model
        pycolmap.extract_features(
            database,
            stage,
            image_names=names,
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=options,
            device=pycolmap.Device.cpu,
        )
        db = pycolmap.Database.open(database)
        try:
            records = {n: db.read_image_with_name(n) for n in names}
            missing = [n for n, r in records.items() if r is None]
            if missing:
                raise SfmError(f"camera {group!r}: COLMAP could not read images {missing}")
            ids = {r.camera_id for r in records.values()}
            if len(ids) != 1:
                raise SfmError(f"camera {group!r}: images got {len(ids)} COLMAP cameras, expected 1")
            camera = db.read_camera(ids.pop())
        finally:
            db.close()
        if group in known:
            _, width, height, _ = known[group]
            if (camera.width, camera.height) != (width, height):
                raise SfmError(
                    f"camera {group!r}: images are {camera.width}x{camera.height}, "
                    f"the given intrinsics are for {width}x{height}"
                )
        camera_ids[group] = camera.camera_id
    return camera_ids


def _match(database: Path, config: SfmSettings) -> None:
    options = pycolmap.FeatureMatchingOptions()
    options.num_threads = config.num_threads
    options.guided_matching = config.guided_matching
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = config.seed  # COLMAP's default -1 leaves it unseeded
    if config.matcher == "exhaustive":
        pycolmap.match_exhaustive(database, matching_options=options, verification_options=verification,
                                  device=pycolmap.Device.cpu)
    elif config.matcher == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = config.sequential_overlap
        pycolmap.match_sequential(
            database, matching_options=options, pairing_options=pairing, verification_options=verification,
            device=pycolmap.Device.cpu,
        )
    else:  # _check_config refused anything else
        raise AssertionError(config.matcher)


def _map(database, stage, work_dir, camera_ids, known, refine_intrinsics, config):
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = config.num_threads
    options.random_seed = config.seed
    options.mapper.random_seed = config.seed
    options.min_num_matches = config.min_num_matches
    fixed = {camera_ids[g] for g in known} if not refine_intrinsics else set()
    options.constant_cameras = fixed
    if fixed and len(fixed) == len(camera_ids):
        # Every camera is known and fixed: also switch off intrinsics refinement globally
        # (bundle adjustment and the absolute-pose refinement of newly registered images).
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
    output = work_dir / "sparse"
    if output.exists():
        shutil.rmtree(output)
    output.mkdir()
    db = pycolmap.Database.open(str(database))
    try:
        num_images = int(db.num_images())
    finally:
        db.close()
    with counter("SfM mapping (images registered)", num_images) as registered:
        return pycolmap.incremental_mapping(database, stage, output, options=options, next_image_callback=registered)


# ---------------------------------------------------------------------------------- results
def _result(rec, images, camera_ids, known, refine_intrinsics, num_models, work_dir) -> SfmResult:
    group_of_camera = {cid: g for g, cid in camera_ids.items()}
    registered = {}
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        T = np.eye(4)
        T[:3, :4] = image.cam_from_world().matrix()
        registered[image.name] = RegisteredImage(
            name=image.name,
            group=image_group(image.name),
            camera_id=int(image.camera_id),
            T_cam_world=T,
            num_points3D=int(image.num_points3D),
        )
    cameras = {}
    for camera_id, camera in rec.cameras.items():
        group = group_of_camera[camera_id]
        fixed = group in known and not refine_intrinsics
        params = np.array(camera.params, dtype=float)
        if fixed and not np.allclose(params, known[group][3], rtol=1e-9, atol=1e-9):
            # Would mean pycolmap ignored constant_cameras: refuse rather than return poses
            # solved with intrinsics other than the caller's.
            raise SfmError(f"camera {group!r}: intrinsics were to stay fixed but changed to {params}")
        cameras[group] = SfmCamera(
            group=group,
            model=camera.model.name,
            width=int(camera.width),
            height=int(camera.height),
            params=params,
            fixed=fixed,
        )
    ids = sorted(rec.points3D)
    points = [rec.points3D[i] for i in ids]
    xyz = np.array([p.xyz for p in points], dtype=float).reshape(-1, 3)
    errors = np.array([p.error for p in points], dtype=float)
    tracks = np.array([p.track.length() for p in points], dtype=int)
    colors = np.array([p.color for p in points], dtype=np.uint8).reshape(-1, 3)
    model_dir = _write_model(rec, work_dir / "model")
    return SfmResult(
        images=registered,
        cameras=cameras,
        points3D=xyz,
        point3D_ids=np.array(ids, dtype=np.int64),
        point_errors=errors,
        track_lengths=tracks,
        point_colors=colors,
        mean_reprojection_error=float(rec.compute_mean_reprojection_error()),
        unregistered=sorted(set(images) - set(registered)),
        num_input_images=len(images),
        num_models=num_models,
        model_dir=model_dir,
    )


def _write_model(rec, model_dir: Path) -> Path:
    """Writes the model to a temporary folder beside ``model_dir``, then swaps it in."""
    tmp = Path(tempfile.mkdtemp(prefix=".model-", dir=model_dir.parent))
    rec.write(tmp)
    if model_dir.exists():
        shutil.rmtree(model_dir)
    os.replace(tmp, model_dir)
    return model_dir


def require_registered(result: SfmResult, required: Iterable[str]) -> None:
    """Raises :class:`SfmError` naming each required image, or camera group, without a pose.

    A group (camera) counts as registered when at least one of its images is.
    """
    names = set(result.images) | set(result.unregistered)
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(image_group(name), []).append(name)
    missing = []
    for item in required:
        if item in groups:
            if not any(n in result.images for n in groups[item]):
                missing.append(f"camera {item!r} (none of its {len(groups[item])} images)")
        elif item in names:
            if item not in result.images:
                missing.append(f"image {item!r}")
        else:
            raise SfmError(f"required {item!r} is neither an input image nor a camera group")
    if missing:
        raise SfmError(
            f"SfM could not register {', '.join(missing)}: {result.num_registered} of "
            f"{result.num_input_images} images registered in the largest of "
            f"{result.num_models} models; model in {result.model_dir}",
            result,
        )
