"""The camera-pose solve as named stages: read VIO, reconstruct, align devices, rig BA, ground,
assemble. See docs/camera-poses.md.

SfM of the exo frames -> each RGB frame localized against it -> each device's VIO aligned to
it (RANSAC Umeyama, then a joint reprojection fit) -> one rig bundle adjustment (with floor
points from the RGB frames) -> world = the first device's VIO frame (metric, z up) -> ground
plane at z = 0 -> the ``CameraPoses`` product.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path, PurePosixPath

import numpy as np
from threadpoolctl import threadpool_limits

from eh_core.calibration.alignment import AlignmentError, Similarity, align_device
from eh_core.calibration.device_alignment import refine_device_alignment
from eh_core.calibration.floor_points import FloorPointsSettings, PosedImage, floor_points, match_frame_pairs
from eh_core.calibration.ground_plane import (
    GroundPlane,
    HeadHeightCheck,
    check_head_heights,
    fit_ground_plane,
    gravity_aligned_world,
)
from eh_core.calibration.reconstruction import (
    Reconstruction,
    calibration_rows,
    ego_frames,
    frame_name,
    read_workplace,
    reconstruct,
    sfm_inputs,
)
from eh_core.calibration.release_alignment import agreement, file_alignments
from eh_core.calibration.rig_ba import Observations, RigSolution, bundle_adjust_rig
from eh_core.calibration.settings import CameraPosesError, CameraPosesSettings, check_settings, localization_config
from eh_core.calibration.sfm import SfmError, image_group
from eh_core.calibration.vio import EgoDevice, read_ego_device, uses_mps
from eh_core.calibration.face_resection import resect_exo_cameras, with_resection
from eh_core.calibration.wearer_faces import (
    ExoCamera,
    Skeletons,
    WearerFacesSettings,
    associate,
    face_agreement,
    fit_offsets,
)
from eh_core.camera_poses import MAX_PARAMS, STATIC_FRAME, CameraPoses
from eh_core.cameras.transforms import invert_rigid, mean_pose
from eh_core.capture import ClipManifest, read_manifest
from eh_core.capture.alignment_files import COLMAP_FROM_ARIA, read_alignment_files
from eh_core.capture.estimates import KEYPOINTS2D_FILE, read_keypoints2d

UP = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass(frozen=True)
class SolveReport:
    """What :func:`solve_camera_poses_with_report` found, for asset checks and benchmarks."""

    source: str
    vio_source: str
    exo_cameras: list
    registered_exo: list
    missing_exo: list
    ego_images: dict  # device -> RGB frames given to SfM
    registered_ego: dict  # device -> RGB frames SfM registered
    device_inliers: dict  # device -> inlier frames of the RANSAC alignment
    device_scale: dict  # device -> scale of its VIO world into the world (1 = consistent metric)
    num_points3D: int
    ground_inliers: int
    ground_tilt_deg: float  # angle between VIO gravity (+z) and the fitted ground normal
    head_check_passed: bool
    head_check_message: str
    head_height_median_m: float
    seconds: dict  # stage -> wall seconds
    ego_localization: dict = dataclasses.field(default_factory=dict)  # device -> figures of the joint fit
    bundle_adjustment: dict = dataclasses.field(default_factory=dict)  # figures of the rig BA (empty: none)
    head_height_min_m: float = float("nan")  # lowest / highest head above the ground, any device and frame
    head_height_max_m: float = float("nan")
    # colmap/workplace alignment files (release): {"used": True, "devices": device -> agreement
    # figures of our own alignment (release_alignment.agreement), "our_alignment_error": str}
    alignment_files: dict = dataclasses.field(default_factory=dict)
    rig_radius_m: float = float("nan")  # median distance of the exo cameras from their centroid
    # wearer_faces.face_agreement of the product (gt-free; empty: no estimates/keypoints2d.parquet)
    face_agreement: dict = dataclasses.field(default_factory=dict)
    # face_resection.FaceResection.figures() of the stage (empty: off, or no keypoints / SfM points)
    face_resection: dict = dataclasses.field(default_factory=dict)


def device_scale_inconsistency_m(device_scale: dict, rig_radius_m: float) -> float:
    """(m) what the devices' disagreement on scale means across the rig: the largest departure of
    a device's VIO -> world scale from 1 (VIO is metric, the first device defines the world) times
    the rig's radius. A rig in a wrong basin has the devices' VIO worlds disagree by 0.2-0.5 %
    (docs/camera-poses.md): 1-3 cm on a 5 m ring, the size of the position bar; NaN without a radius."""
    deviation = max((abs(float(v) - 1.0) for v in device_scale.values()), default=0.0)
    return float(deviation * rig_radius_m)


def rig_radius(poses: CameraPoses) -> float:
    """(m) median distance of the exo cameras (static rows) from their centroid; NaN with fewer than 2."""
    centres = poses.T_world_cam[poses.frame == STATIC_FRAME][:, :3, 3]
    if len(centres) < 2:
        return float("nan")
    return float(np.median(np.linalg.norm(centres - centres.mean(0), axis=1)))


@dataclasses.dataclass(frozen=True)
class Inputs:
    """What the stages read: the clip, each device's VIO, and the images for SfM.

    ego      device -> EgoDevice;  source: ``sfm`` or ``colmap_workplace``;  localize: RGB frames
    are localized against the exo model;  images / cameras: SfM's inputs (``sfm_inputs``);
    ego_images: device -> RGB frames given to SfM;  ego_calib: device -> EgoDevice at the frames
    that calibrate it (``calibration_rows``; ``ego`` itself unless localized);  skeletons: the
    exo views' 2D poses of ``estimates/keypoints2d.parquet`` for the wearer faces (None: not used)
    """

    manifest: ClipManifest
    root: Path
    devices: list
    ego: dict
    source: str
    localize: bool
    images: dict
    cameras: dict
    ego_images: dict
    ego_calib: dict
    skeletons: Skeletons | None = None


@dataclasses.dataclass(frozen=True)
class DeviceFits:
    """Each device's VIO world in the SfM model (``align_devices``).

    S_vio_sfm       device -> Similarity, SfM model -> the device's VIO world
    inliers         device -> RANSAC inlier frames
    registered_ego  device -> RGB frames registered (PnP or SfM)
    figures         device -> figures of the joint fit (localized only)
    fits            device -> device_alignment.DeviceAlignment (localized only)
    """

    S_vio_sfm: dict
    inliers: dict
    registered_ego: dict
    figures: dict
    fits: dict


@dataclasses.dataclass(frozen=True)
class Grounded:
    """The final world (``ground``): ``S_final_sfm`` model -> world, ``S_final_vio`` device ->
    (its VIO world -> world), ``S_world_vio`` the same before grounding, the plane, the tilt of
    its normal from VIO's up (deg) and the head-height check."""

    S_final_sfm: Similarity
    S_final_vio: dict
    S_world_vio: dict
    plane: GroundPlane
    tilt_deg: float
    head_check: HeadHeightCheck


class _Stopwatch:
    """Wall seconds per stage (a stage may be timed in several pieces)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.clock = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self.clock
        self.clock = now


def _manifest(manifest_or_capture_dir) -> ClipManifest:
    if isinstance(manifest_or_capture_dir, ClipManifest):
        return manifest_or_capture_dir
    return read_manifest(Path(manifest_or_capture_dir))


# --------------------------------------------------------------------------- stages
def read_inputs(manifest: ClipManifest, config: CameraPosesSettings) -> Inputs:
    """Stage "read VIO": every device's VIO at the clip's frames, the source, SfM's inputs."""
    root = Path(manifest.root)
    devices = manifest.ego_devices
    if not devices:
        raise CameraPosesError(f"{root}: no Aria device: the world (metric, z up) comes from VIO")
    ego = {d: read_ego_device(root, manifest, d, config.vio_source, config.mps_time_tolerance_us) for d in devices}
    source = config.source
    if source == "auto":
        source = "colmap_workplace" if (manifest.has_colmap or config.colmap_workplace_dir) else "sfm"
    localize = source == "sfm" and config.localize_ego
    images, cameras, ego_images = sfm_inputs(root, manifest, ego, config, with_ego=not localize or config.ego_in_sfm)
    # Localized, a device's similarity is fitted on a fixed budget of its frames (cost flat in
    # frames: issue 15); every frame's pose still comes from its VIO through that similarity.
    ego_calib = ({d: t.subset(calibration_rows(t.frames, config.calibration_max_frames_per_device,
                                               FloorPointsSettings().frame_offsets)) for d, t in ego.items()}
                 if localize else ego)
    skeletons = None
    keypoints_file = root / "estimates" / KEYPOINTS2D_FILE
    if keypoints_file.is_file():  # the gt-free face check; in the rig BA too with ba_wearer_faces
        skeletons = Skeletons.from_keypoints2d(read_keypoints2d(root), manifest.exo_cameras)
    return Inputs(manifest, root, devices, ego, source, localize, images, cameras, ego_images, ego_calib, skeletons)


def reconstruct_clip(inputs: Inputs, config: CameraPosesSettings, lap=lambda stage: None) -> Reconstruction:
    """Stage "reconstruct": the exo model (SfM with the RGB frames localized, or the workplace);
    raises SfmError naming the exo cameras without a pose (unless ``require_all_exo`` is off)."""
    if inputs.source == "colmap_workplace":
        workplace = _workplace(inputs, config)
        recon = read_workplace(workplace, inputs.images, inputs.manifest.sequence_config)
        # A solved model holds the RGB frames it holds: align each device on all of them.
        frames = set(int(f) for f in inputs.manifest.frames)
        for d in inputs.devices:
            inputs.ego_images[d] = sorted(f for f in (int(PurePosixPath(n).stem) for n in recon.T_cam_world
                                                      if image_group(n) == f"{d}/rgb") if f in frames)
    else:
        recon = reconstruct(inputs.images, inputs.cameras, config,
                            ego_frames(inputs.root, inputs.manifest, inputs.ego_calib) if inputs.localize else None,
                            lap)
    missing_exo = _missing_exo(inputs, recon)
    if missing_exo and config.require_all_exo:
        raise SfmError(
            f"{inputs.root}: exo camera(s) {', '.join(missing_exo)} not registered by {inputs.source} "
            f"({len(recon.T_cam_world)} of {len(inputs.images)} images have a pose); their poses would be unknown"
        )
    return recon


def _workplace(inputs: Inputs, config: CameraPosesSettings) -> Path:
    return Path(config.colmap_workplace_dir) if config.colmap_workplace_dir else inputs.root / "colmap" / "workplace"


def align_with_files(inputs: Inputs, recon: Reconstruction, config: CameraPosesSettings) -> tuple[DeviceFits, dict]:
    """``align_devices``, except where the workplace holds the release's alignment files
    (``colmap_from_aria_transforms.pkl``): then each device's transform is the file's, and our own
    alignment (when it succeeds) is measured against it (``release_alignment.agreement``)."""
    files = read_alignment_files(_workplace(inputs, config)) if inputs.source == "colmap_workplace" else None
    if files is None:
        return align_devices(inputs, recon, config), {}
    anchor = inputs.manifest.sequence_config.get("anchor_ego_camera", "aria01")
    theirs = file_alignments(files, inputs.devices, anchor, _workplace(inputs, config) / COLMAP_FROM_ARIA)
    try:
        fits, failure = align_devices(inputs, recon, config), ""
    except AlignmentError as exc:  # e.g. a model without Aria frames: the files alone align
        empty = {d: [] for d in inputs.devices}
        fits, failure = DeviceFits(dict(theirs), {d: 0 for d in inputs.devices}, empty, {}, {}), str(exc)
    figures = {d: agreement(fits.S_vio_sfm[d], theirs[d], inputs.ego[d].T_vio_cam["rgb"][:, :3, 3])
               for d in inputs.devices} if not failure else {}
    return dataclasses.replace(fits, S_vio_sfm=dict(theirs)), {"used": True, "anchor": anchor, "devices": figures,
                                                               "our_alignment_error": failure}


def _missing_exo(inputs: Inputs, recon: Reconstruction) -> list:
    registered_groups = {image_group(n) for n in recon.T_cam_world}
    return [c for c in inputs.manifest.exo_cameras if c not in registered_groups]


def align_devices(inputs: Inputs, recon: Reconstruction, config: CameraPosesSettings) -> DeviceFits:
    """Stage "align devices": each device's SfM model -> VIO similarity. Localized: from the 2D-3D
    matches of all its frames; else RANSAC on the SfM and VIO centres of its registered frames
    (SfM onto VIO keeps the RANSAC gate metric: docs/camera-poses.md)."""
    ego, ego_images = inputs.ego_calib, inputs.ego_images
    S_vio_sfm, inliers, registered_ego, ego_fit, fits = {}, {}, {}, {}, {}
    for d in inputs.devices:
        if recon.localizations is not None:
            S_vio_sfm[d], inliers[d], registered_ego[d], (ego_fit[d], fits[d]) = _align_localized(
                d, ego[d], recon, config)
            ego_images[d] = [int(f) for f in ego[d].frames]
            continue
        frame_row = {int(f): i for i, f in enumerate(ego[d].frames)}
        names = [f"{d}/rgb/{frame_name(f)}" for f in ego_images[d]]
        reg = [(f, n) for f, n in zip(ego_images[d], names) if n in recon.T_cam_world]
        registered_ego[d] = [f for f, _ in reg]
        src = np.array([invert_rigid(recon.T_cam_world[n])[:3, 3] for _, n in reg]).reshape(-1, 3)
        dst = np.array([ego[d].T_vio_cam["rgb"][frame_row[f]][:3, 3] for f, _ in reg]).reshape(-1, 3)
        S_vio_sfm[d], inl = align_device(
            d, src, dst, min_pairs=config.min_registered_frames, min_inlier_ratio=config.min_inlier_ratio,
            iterations=config.ransac_iterations, sample_size=config.ransac_sample_size,
            inlier_mse=config.ransac_inlier_mse, seed=0)
        inliers[d] = int(inl.sum())
    return DeviceFits(S_vio_sfm, inliers, registered_ego, ego_fit, fits)


def _align_localized(device: str, track: EgoDevice, recon: Reconstruction, config: CameraPosesSettings):
    """(S_vio_sfm, RANSAC inlier count, registered frames, fit figures) of one device from its
    localized RGB frames (``device_alignment.refine_device_alignment``)."""
    names = [f"{device}/rgb/{frame_name(f)}" for f in track.frames]
    fit = refine_device_alignment(
        device, [recon.localizations[n] for n in names], track.T_vio_cam["rgb"], track.lenses["rgb"],
        localization_config(config), min_registered=config.min_registered_frames,
        min_inlier_ratio=config.min_inlier_ratio, ransac_iterations=config.ransac_iterations,
        ransac_sample_size=config.ransac_sample_size, ransac_inlier_mse=config.ransac_inlier_mse)
    registered = [int(track.frames[i]) for i in fit.registered]
    figures = {"frames_used": len(fit.frames_used), "matches_used": fit.num_residuals, "rms_px": fit.rms_px,
               "initial_rms_px": fit.initial_rms_px,
               "matches_per_frame_median": float(np.median([recon.localizations[n].num_matches for n in names])),
               "pnp_inliers_median": float(np.median([recon.localizations[n].num_inliers for n in names]))}
    return fit.S_model_vio.inverse(), fit.ransac_inliers, registered, (figures, fit)


def adjust_rig(inputs: Inputs, recon: Reconstruction, device_fits: DeviceFits, config: CameraPosesSettings):
    """Stage "rig BA": ``bundle_adjust_rig`` on a localized reconstruction, then again with the
    floor points (``ba_ring_points``); returns (recon in the first device's VIO frame, S_vio_sfm
    with that frame as "sfm", figures). The devices' frames are those that calibrate them."""
    devices, ego = inputs.devices, inputs.ego_calib
    first = devices[0]
    S_w_sfm = device_fits.S_vio_sfm[first]
    exo_obs, exo_init = {}, {}
    for cam in inputs.manifest.exo_cameras:
        names = [n for n in recon.T_cam_world if image_group(n) == cam]
        if cam not in recon.observations or not names:
            continue
        T = S_w_sfm.apply_to_poses(np.stack([recon.T_cam_world[n] for n in names]))
        mean = mean_pose(invert_rigid(T))  # several frames of a static camera: start from their mean
        R_world_cam, centre = mean[:3, :3].copy(), mean[:3, 3].copy()
        init = np.eye(4)
        init[:3, :3] = R_world_cam.T
        init[:3, 3] = -R_world_cam.T @ centre
        exo_init[cam] = init
        rows, uv = recon.observations[cam]
        exo_obs[cam] = Observations(recon.cameras[cam], rows, uv)
    dev_obs, S_init = {}, {}
    for d in devices:
        track = ego[d]
        locs = [recon.localizations[f"{d}/rgb/{frame_name(f)}"] for f in track.frames]
        gate = device_fits.fits[d].match_gate
        rows = np.concatenate([loc.point_rows[g] for loc, g in zip(locs, gate)])
        uv = np.concatenate([loc.points2D[g] for loc, g in zip(locs, gate)])
        frame_rows = np.concatenate([np.full(int(g.sum()), i) for i, g in enumerate(gate)])
        dev_obs[d] = (track.T_vio_cam["rgb"], Observations(track.lenses["rgb"], rows.astype(np.int64),
                                                           uv.reshape(-1, 2), frame_rows.astype(np.int64)))
        S_init[d] = Similarity.identity() if d == first else S_w_sfm @ device_fits.S_vio_sfm[d].inverse()
    solution = bundle_adjust_rig(S_w_sfm.apply(recon.points3D), exo_init, exo_obs, dev_obs, S_init,
                                 gate_px=config.ego_refine_gate_px, gravity_metric=config.ba_gravity_metric_vio,
                                 analytic_jacobian=config.ba_analytic_jacobian)
    floor_figures = {}
    if config.ba_ring_points and recon.frame_features is not None:
        # The RGB frames' descriptor matches read no pose: found once, they serve every round (a
        # third of a round's time on a 600-frame, 4-wearer clip).
        defaults = FloorPointsSettings()
        frame_pairs = (match_frame_pairs(_posed_rgb(solution, recon, devices, ego)[0], defaults.frame_offsets,
                                         defaults.ratio) if config.ba_floor_rounds > 0 else [])
        solution, floor_figures = floor_point_rounds(
            solution, lambda current, gate: _with_floor_points(current, recon, exo_obs, dev_obs, devices, ego, config,
                                                               gate, frame_pairs,
                                                               inputs.skeletons if config.ba_wearer_faces else None),
            config)
    T_cam_world = {n: solution.T_cam_world[image_group(n)] for n in recon.T_cam_world
                   if image_group(n) in solution.T_cam_world}
    new = dataclasses.replace(recon, T_cam_world=T_cam_world, points3D=solution.points)
    S_new = {d: solution.S_world_vio[d].inverse() for d in devices}
    figures = {"rms_px_exo": solution.rms_px["exo"], "rms_px_ego": solution.rms_px["ego"],
               **{f"observations_{k}": v for k, v in solution.num_observations.items()},
               **{f"ring_{k}": v for k, v in floor_figures.items()}}
    return new, S_new, figures


def exo_motion(a: RigSolution, b: RigSolution) -> tuple[float, float]:
    """(deg, m) the largest rotation and centre change of an exo camera between two solutions
    (cameras of both; (0, 0) when none)."""
    deg, metres = 0.0, 0.0
    for cam in set(a.T_cam_world) & set(b.T_cam_world):
        Ta, Tb = a.T_cam_world[cam], b.T_cam_world[cam]
        cosine = (np.trace(Ta[:3, :3] @ Tb[:3, :3].T) - 1.0) / 2.0
        deg = max(deg, float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))))
        metres = max(metres, float(np.linalg.norm(invert_rigid(Ta)[:3, 3] - invert_rigid(Tb)[:3, 3])))
    return deg, metres


def floor_point_rounds(solution: RigSolution, one_round, config: CameraPosesSettings) -> tuple[RigSolution, dict]:
    """Floor points found and bundle-adjusted again under each round's poses, to a fixed point.

    ``one_round(solution, gate_px) -> (solution, figures)`` finds the floor points under
    ``solution`` (exo search radius ``gate_px``) and runs the rig BA with them. The radius of round
    k is ``ba_floor_gate_px[k]`` (the last repeats): a wide first radius finds the right keypoints
    although the start is several px off, where a narrow one keeps only those that agree with the
    start (a self-confirming basin, docs/camera-poses.md). Stops when the exo poses moved less than
    ``ba_floor_stop_deg`` and ``ba_floor_stop_m`` in a round with the last radius, or after
    ``ba_floor_rounds``. Figures: the last round's, plus ``rounds`` and each round's motion."""
    gates = tuple(config.ba_floor_gate_px)
    figures: dict = {}
    motions = []
    for k in range(config.ba_floor_rounds):
        gate = float(gates[min(k, len(gates) - 1)])
        refined, figures = one_round(solution, gate)
        motion = exo_motion(solution, refined)
        motions.append(motion)
        solution = refined
        if k >= len(gates) - 1 and motion[0] < config.ba_floor_stop_deg and motion[1] < config.ba_floor_stop_m:
            break
    figures = {**figures, "rounds": len(motions),
               "last_motion_deg": motions[-1][0] if motions else 0.0,
               "last_motion_m": motions[-1][1] if motions else 0.0,
               "converged": bool(motions) and motions[-1][0] < config.ba_floor_stop_deg
               and motions[-1][1] < config.ba_floor_stop_m}
    return solution, figures


def _posed_rgb(solution: RigSolution, recon: Reconstruction, devices, ego: dict) -> tuple[list, list]:
    """Every calibrating RGB frame as a ``PosedImage`` under ``solution`` (devices in order, frames
    ascending), and its (device, row in ``ego[device]``)."""
    rgb, rgb_key = [], []
    for d in devices:
        track = ego[d]
        S = solution.S_world_vio[d]
        for i, f in enumerate(track.frames):
            name = f"{d}/rgb/{frame_name(f)}"
            T_vio = track.T_vio_cam["rgb"][i]
            T = np.eye(4)  # rigid world -> camera with the similarity's rotation and centre (a scale changes no projection)
            R_world_cam = S.R @ T_vio[:3, :3]
            T[:3, :3] = R_world_cam.T
            T[:3, 3] = -R_world_cam.T @ S.apply(T_vio[:3, 3][None])[0]
            feats = recon.frame_features[name]
            rgb.append(PosedImage(name, T, track.lenses["rgb"][i], feats.keypoints, feats.descriptors, int(f)))
            rgb_key.append((d, i))
    return rgb, rgb_key


def _with_floor_points(solution: RigSolution, recon: Reconstruction, exo_obs: dict, dev_obs: dict, devices,
                       ego: dict, config: CameraPosesSettings, gate_px: float,
                       frame_pairs: list, skeletons: Skeletons | None = None) -> tuple[RigSolution, dict]:
    """A rig BA from ``solution`` with the points of ``floor_points`` added (their exo and RGB
    observations; exo search radius ``gate_px``) and, given ``skeletons``, the wearers' faces
    (``wearer_faces``, associated under ``solution``); returns (solution, figures). The added
    points are not returned with the model's (the ground plane is fitted to the SfM points, as
    without them). ``frame_pairs``: ``match_frame_pairs`` of the RGB frames of ``_posed_rgb``, found once."""
    rgb, rgb_key = _posed_rgb(solution, recon, devices, ego)
    exo_images = []
    for name in sorted(recon.T_cam_world):
        cam = image_group(name)
        if cam in exo_obs and name in recon.frame_features:
            feats = recon.frame_features[name]
            exo_images.append(PosedImage(name, solution.T_cam_world[cam], exo_obs[cam].lens, feats.keypoints,
                                         feats.descriptors))
    settings = FloorPointsSettings(exo_gate_px=gate_px, exo_ratio_radius_px=config.ba_floor_ratio_radius_px)
    found = floor_points(rgb, exo_images, settings, pairs=frame_pairs)
    faces, offsets, face_figures = _wearer_faces(solution, skeletons, exo_obs, devices, ego)
    if not len(found.points) and not faces:
        return solution, {**found.figures, **face_figures}
    n0 = len(solution.points)
    points = np.r_[solution.points, found.points]
    exo_new = dict(exo_obs)
    for e, (rows, uv) in found.exo.items():
        cam = image_group(exo_images[e].name)
        o = exo_new[cam]
        exo_new[cam] = Observations(o.lens, np.r_[o.point_rows, n0 + rows], np.r_[o.uv, uv])
    dev_new = dict(dev_obs)
    for i, (rows, uv) in found.ego.items():
        d, frame_row = rgb_key[i]
        T_vio_cam, o = dev_new[d]
        dev_new[d] = (T_vio_cam, Observations(o.lens, np.r_[o.point_rows, n0 + rows], np.r_[o.uv, uv],
                                              np.r_[o.frame_rows, np.full(len(rows), frame_row)]))
    refined = bundle_adjust_rig(points, solution.T_cam_world, exo_new, dev_new, solution.S_world_vio,
                                gate_px=config.ego_refine_gate_px, gravity_metric=config.ba_gravity_metric_vio,
                                max_nfev=config.ba_ring_max_nfev, analytic_jacobian=config.ba_analytic_jacobian,
                                faces=faces, face_offsets=offsets, face_gate_sigmas=WearerFacesSettings().gate_sigmas)
    if faces:  # figures of the faces only where they entered the BA
        face_figures["faces_used"] = refined.num_observations["faces"]
        face_figures["faces_rms_sigmas"] = refined.rms_px["faces"]
    return dataclasses.replace(refined, points=refined.points[:n0]), {**found.figures, **face_figures}


def _wearer_faces(solution: RigSolution, skeletons: Skeletons | None, exo_obs: dict, devices, ego: dict):
    """(device -> FaceObservations, device -> (5, 3) starting offsets, figures) of the wearers'
    faces in the exo images under ``solution`` (``wearer_faces``): offsets from the previous
    round, or fitted with the rig held where a device has none yet. Nothing without skeletons."""
    if skeletons is None:
        return {}, {}, {}
    cameras = {c: ExoCamera(solution.T_cam_world[c], exo_obs[c].lens) for c in solution.T_cam_world if c in exo_obs}
    start = {d: solution.face_offsets.get(d, np.zeros((5, 3))) for d in devices}
    faces = associate(skeletons, cameras, {d: (ego[d].frames, ego[d].T_vio_cam["rgb"], solution.S_world_vio[d],
                                               start[d]) for d in devices})
    offsets = {d: start[d] if d in solution.face_offsets else
               fit_offsets(faces[d], cameras, ego[d].T_vio_cam["rgb"], solution.S_world_vio[d], start[d])
               for d in faces}
    return faces, offsets, {"faces_associated": int(sum(len(f) for f in faces.values()))}


def _heads(ego: dict, devices, S_by_device: dict) -> tuple[np.ndarray, list[str]]:
    """(N, 3) every device's head (midpoint of its SLAM cameras) at every frame under
    ``S_by_device``, and their labels ``device@frame``."""
    points, labels = [], []
    for d in devices:
        centres = (ego[d].T_vio_cam["left"][:, :3, 3] + ego[d].T_vio_cam["right"][:, :3, 3]) / 2
        points.append(S_by_device[d].apply(centres))
        labels += [f"{d}@{int(f):05d}" for f in ego[d].frames]
    return np.concatenate(points), labels


def ground(inputs: Inputs, recon: Reconstruction, S_vio_sfm: dict, config: CameraPosesSettings) -> Grounded:
    """Stage "ground": world = the first device's VIO frame (metric, z up), turned and shifted so
    that the ground plane fitted to the model's points is z = 0; checks the heads' heights."""
    devices = inputs.devices
    S_world_sfm = S_vio_sfm[devices[0]]
    S_world_vio = {d: S_world_sfm @ S_vio_sfm[d].inverse() for d in devices}
    heads_world, head_labels = _heads(inputs.ego, devices, S_world_vio)
    plane = fit_ground_plane(S_world_sfm.apply(recon.points3D), threshold=config.ground_threshold_m,
                             iterations=config.ground_iterations, up=UP.copy(),
                             max_tilt_deg=config.ground_max_tilt_deg, min_inliers=config.ground_min_inliers,
                             max_below_fraction=config.ground_max_below_fraction)
    T_ground_world = gravity_aligned_world(plane, heads_world)
    tilt = float(np.degrees(np.arccos(np.clip(abs(plane.normal[2]), -1.0, 1.0))))
    S_final_vio = {d: T_ground_world @ S_world_vio[d] for d in devices}
    heads_final, _ = _heads(inputs.ego, devices, S_final_vio)
    head_check = check_head_heights(GroundPlane(UP.copy(), 0.0, np.ones(len(heads_final), bool)),
                                    heads_final, config.head_min_height_m, config.head_max_height_m,
                                    names=head_labels)
    return Grounded(T_ground_world @ S_world_sfm, S_final_vio, S_world_vio, plane, tilt, head_check)


def assemble(inputs: Inputs, recon: Reconstruction, device_fits: DeviceFits, world: Grounded) -> CameraPoses:
    """Stage "assemble": one row per exo camera (the mean of its frames' poses) and per (stream,
    frame) of every device."""
    views, frames, models, widths, heights, params, poses = [], [], [], [], [], [], []
    for cam in inputs.manifest.exo_cameras:
        names = [n for n in recon.T_cam_world if image_group(n) == cam]
        if not names:
            continue
        T_world_cams = invert_rigid(world.S_final_sfm.apply_to_poses(np.stack([recon.T_cam_world[n] for n in names])))
        lens = recon.cameras[cam]
        views.append(cam), frames.append(STATIC_FRAME), models.append(lens.model)
        widths.append(lens.width), heights.append(lens.height), params.append(lens.padded())
        poses.append(mean_pose(T_world_cams))  # a static camera solved in several frames
    for d in inputs.devices:
        track = inputs.ego[d]
        for stream in ("rgb", "left", "right"):
            T_cam_world = world.S_final_vio[d].apply_to_poses(invert_rigid(track.T_vio_cam[stream]))
            poses += list(invert_rigid(T_cam_world))
            views += [f"{d}/{stream}"] * len(track.frames)
            frames += track.frames.tolist()
            for lens in track.lenses[stream]:
                models.append(lens.model), widths.append(lens.width), heights.append(lens.height)
                params.append(lens.params)
    registered_ego, inliers = device_fits.registered_ego, device_fits.inliers
    return CameraPoses(
        view=np.array(views, dtype=str),
        frame=np.asarray(frames, dtype=np.int64),
        model=np.array(models, dtype=str),
        width=np.asarray(widths, dtype=np.int64),
        height=np.asarray(heights, dtype=np.int64),
        params=np.asarray(params, dtype=np.float64).reshape(-1, MAX_PARAMS),
        T_world_cam=np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4),
        ground_normal=[0.0, 0.0, 1.0],
        ground_offset=0.0,
        source=inputs.source,
        devices={d: {"registered_frames": len(registered_ego[d]),
                     "inlier_ratio": inliers[d] / max(len(registered_ego[d]), 1),
                     "T_world_vio": world.S_final_vio[d].matrix.tolist()} for d in inputs.devices},
        exo_reprojection_error_px=float(recon.mean_reprojection_error),
    )


def resect_onto_faces(inputs: Inputs, recon: Reconstruction, world: Grounded, product: CameraPoses,
                      config: CameraPosesSettings) -> tuple[CameraPoses, dict]:
    """Stage "face resection" (``exo_face_resection``): each exo camera moved along its SIFT valley
    to where the wearers' faces put it (``face_resection``; its SfM points, in the final world,
    keep their bearings); returns (product, figures). Only for a solve of our own SfM model with
    the capture's 2D keypoints: a workplace's (the release's) poses are taken as they are."""
    if not config.exo_face_resection or inputs.skeletons is None or inputs.source != "sfm" or not recon.observations:
        return product, {}
    anchors = {cam: world.S_final_sfm.apply(recon.points3D[np.unique(rows)])
               for cam, (rows, _) in recon.observations.items()}
    result = resect_exo_cameras(product, inputs.skeletons, anchors)
    return with_resection(product, result), result.figures()


def _finite_extreme(fn, values) -> float:
    """``fn`` (nanmin / nanmax) of ``values``; NaN when none is finite."""
    values = np.asarray(values, dtype=np.float64)
    return float(fn(values)) if np.isfinite(values).any() else float("nan")


# --------------------------------------------------------------------------- the solve
def solve_camera_poses(manifest_or_capture_dir, config: CameraPosesSettings = CameraPosesSettings()) -> CameraPoses:
    """Every camera of a clip in one metric, z-up world with the ground at z = 0.

    ``manifest_or_capture_dir``: a ClipManifest (its ``root`` is read) or a capture folder.
    Raises SfmError (an exo camera not registered, naming it), AlignmentError (a device with too
    few registered frames or inliers, naming it), GroundPlaneError (no ground points),
    CameraPosesError / CaptureFormatError (bad settings or inputs).
    """
    return solve_camera_poses_with_report(manifest_or_capture_dir, config)[0]


def solve_camera_poses_with_report(
    manifest_or_capture_dir, config: CameraPosesSettings = CameraPosesSettings()
) -> tuple[CameraPoses, SolveReport]:
    """:func:`solve_camera_poses` plus the figures the asset checks and the benchmark report.

    Runs on one BLAS thread whatever the process's thread settings: the rig BA's cost is flat along
    the exo cameras' ambiguity (docs/camera-poses.md), so a threaded BLAS's other summation order
    moved fencing_s02 by 0.015 deg between ``OMP_NUM_THREADS=1`` and 2; with one thread the
    product is the same under every setting (and the solve was no slower: its products are small)."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _solve_with_report(manifest_or_capture_dir, config)


def _solve_with_report(manifest_or_capture_dir, config: CameraPosesSettings) -> tuple[CameraPoses, SolveReport]:
    check_settings(config)
    watch = _Stopwatch()
    manifest = _manifest(manifest_or_capture_dir)
    if not manifest.ego_devices and config.source in ("auto", "colmap_workplace"):
        return _known_calibration(manifest, config, watch)  # exo only: no VIO, the calibration is the world
    inputs = read_inputs(manifest, config)
    watch.lap("inputs")
    recon = reconstruct_clip(inputs, config, watch.lap)
    missing_exo = _missing_exo(inputs, recon)  # before the rig BA, which keeps only cameras with observations
    watch.lap("localization" if inputs.localize else "sfm")
    device_fits, alignment_files = align_with_files(inputs, recon, config)
    watch.lap("alignment")
    S_vio_sfm, ba_report = device_fits.S_vio_sfm, {}
    if recon.localizations is not None and config.rig_bundle_adjustment:
        recon, S_vio_sfm, ba_report = adjust_rig(inputs, recon, device_fits, config)
        watch.lap("bundle_adjustment")
    world = ground(inputs, recon, S_vio_sfm, config)
    watch.lap("ground")
    product = assemble(inputs, recon, device_fits, world)
    watch.lap("assemble")
    product, resection = resect_onto_faces(inputs, recon, world, product, config)
    watch.lap("face_resection")
    faces = face_agreement(product, inputs.skeletons) if inputs.skeletons is not None else {}
    watch.lap("face_agreement")
    exo, devices = manifest.exo_cameras, inputs.devices
    report = SolveReport(
        source=inputs.source,
        vio_source=",".join(sorted({"mps" if uses_mps(manifest, d, config.vio_source) else "calib"
                                    for d in devices})),
        exo_cameras=list(exo),
        registered_exo=[c for c in exo if c not in missing_exo],
        missing_exo=missing_exo,
        ego_images=inputs.ego_images,
        registered_ego=device_fits.registered_ego,
        device_inliers=device_fits.inliers,
        device_scale={d: float(world.S_world_vio[d].scale) for d in devices},
        num_points3D=int(len(recon.points3D)),
        ground_inliers=world.plane.num_inliers,
        ground_tilt_deg=world.tilt_deg,
        head_check_passed=bool(world.head_check.passed),
        head_check_message=world.head_check.message,
        head_height_median_m=float(world.head_check.median_height),
        seconds=watch.seconds,
        ego_localization=device_fits.figures,
        bundle_adjustment=ba_report,
        head_height_min_m=_finite_extreme(np.nanmin, world.head_check.heights),
        head_height_max_m=_finite_extreme(np.nanmax, world.head_check.heights),
        alignment_files=alignment_files,
        rig_radius_m=rig_radius(product),
        face_agreement=faces,
        face_resection=resection,
    )
    return product, report


def _known_calibration(manifest: ClipManifest, config: CameraPosesSettings, watch: _Stopwatch):
    """An exo-only capture: the poses of its known calibration (``eh_core.calibration.known``)."""
    from eh_core.calibration.known import known_camera_poses

    product = known_camera_poses(manifest, config.colmap_workplace_dir or None)
    watch.lap("known_calibration")
    exo = list(manifest.exo_cameras)
    nan = float("nan")
    report = SolveReport(
        source=product.source, vio_source="none", exo_cameras=exo, registered_exo=exo, missing_exo=[],
        ego_images={}, registered_ego={}, device_inliers={}, device_scale={}, num_points3D=0, ground_inliers=0,
        ground_tilt_deg=nan, head_check_passed=True, head_check_message="no wearers (exo-only capture)",
        head_height_median_m=nan, seconds=watch.seconds)
    return product, report
