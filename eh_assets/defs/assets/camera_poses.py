"""``camera_poses``: every camera of a clip in one metric, z-up world (paper sec. 3, "Camera
Calibration and 3D Localization"). The maths is ``eh_core.calibration.solve.solve_camera_poses``."""

# No `from __future__ import annotations`: Dagster reads the context / resource annotations at runtime.

import dataclasses
import math
from pathlib import Path

import dagster as dg
from pydantic import Field

from eh_assets.defs.executors import HEAVY_RETRY
from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY, clip_asset
from eh_assets.defs.checks import Bar, bar_check, not_measured
from eh_assets.defs.io_manager import SCRATCH_FOLDER, ProductIOManager
from eh_assets.defs.metadata import markdown_table
from eh_core.calibration.settings import CameraPosesSettings
from eh_core.calibration.known import SOURCE as KNOWN_CALIBRATION
from eh_core.calibration.solve import device_scale_inconsistency_m, solve_camera_poses_with_report
from eh_core.calibration.wearer_faces import per_camera
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.human_limits import HEAD_HEIGHT_MAX_M, HEAD_HEIGHT_MIN_M
from eh_core.native_log import counting

ASSET = "camera_poses"
CHECK_REPROJECTION = "exo_reprojection_error"
CHECK_EXO_REGISTERED = "exo_cameras_registered"
CHECK_DEVICES_ALIGNED = "devices_aligned"
CHECK_HEAD_HEIGHTS = "head_heights_plausible"
CHECK_ACCURACY = "accuracy_against_gt"
CHECK_ALIGNMENT_FILES = "alignment_files_agree"
CHECK_DEVICE_SCALES = "device_scales_metric"
CHECK_WEARER_FACES = "wearer_faces_agree"


_DEFAULTS = CameraPosesSettings()
CHECK_FIELDS = ("reprojection_warn_px", "reprojection_error_px", "inlier_ratio_warn", "accuracy_rotation_deg",
                "accuracy_position_m", "accuracy_ego_rotation_deg", "accuracy_ego_position_m", "accuracy_ground_m",
                "device_scale_warn_m", "face_error_warn_sigmas")


class CameraPosesConfig(dg.Config):
    """Settings of the camera_poses asset (``eh_core.calibration.settings.CameraPosesSettings``, whose
    defaults these are) and the thresholds of its checks (``CHECK_FIELDS``)."""

    source: str = Field(_DEFAULTS.source, description="auto: colmap/workplace when the capture has one, else sfm; "
                        "sfm; colmap_workplace (captures with a solved workplace use it)")
    vio_source: str = Field(_DEFAULTS.vio_source, description="auto: MPS closed_loop_trajectory.csv when present, else the "
                            "per-frame calib files; calib; mps")
    exo_frames_per_camera: int = Field(_DEFAULTS.exo_frames_per_camera, description="frames of each static exo camera given to SfM, spread "
                                       "in time (this project: the people moving give more points; 1 frame "
                                       "measured 3.1 cm exo error, 4 frames 2.2 cm, docs/camera-poses.md)")
    ego_frame_step: int = Field(_DEFAULTS.ego_frame_step, description="every k-th ego RGB frame goes to SfM (this project: 10 Hz of 20)")
    ego_max_frames_per_device: int = Field(_DEFAULTS.ego_max_frames_per_device, description="cap on RGB frames per device in SfM (this project)")
    refine_intrinsics: bool = Field(_DEFAULTS.refine_intrinsics, description="refine the known intrinsics in BA (off: held fixed)")
    require_all_exo: bool = Field(_DEFAULTS.require_all_exo, description="fail when an exo camera is not registered (this project: "
                                  "no silently missing camera); False leaves it out and fails the check")
    sfm_max_num_features: int = Field(_DEFAULTS.sfm_max_num_features, description="SIFT features per image (COLMAP default)")
    sfm_max_image_size: int = Field(_DEFAULTS.sfm_max_image_size, description="longest side for SIFT (COLMAP default)")
    sfm_first_octave: int = Field(_DEFAULTS.sfm_first_octave, description="SIFT first octave (COLMAP default)")
    sfm_matcher: str = Field(_DEFAULTS.sfm_matcher, description="exhaustive | sequential (COLMAP default exhaustive)")
    sfm_num_threads: int = Field(_DEFAULTS.sfm_num_threads, description="CPU threads of SfM: SIFT, matching, mapping (this project: 1 is "
                                 "deterministic; 2 moved exo poses by cm between runs)")
    localization_num_threads: int = Field(_DEFAULTS.localization_num_threads, description="CPU threads of the RGB frames' SIFT (this project's "
                                          "2-core machines; deterministic)")
    ransac_iterations: int = Field(_DEFAULTS.ransac_iterations, description="official EgoHumans procrustes_alignment")
    ransac_sample_size: int = Field(_DEFAULTS.ransac_sample_size, description="timestamps per sample, official EgoHumans code")
    ransac_inlier_mse: float = Field(_DEFAULTS.ransac_inlier_mse, description="per-coordinate MSE gate (m^2, SfM mapped onto VIO), "
                                     "official EgoHumans code")
    min_registered_frames: int = Field(_DEFAULTS.min_registered_frames, description="fewest registered RGB frames per device (this project)")
    calibration_max_frames_per_device: int = Field(
        _DEFAULTS.calibration_max_frames_per_device,
        description="localized: RGB frames per device that calibrate (SIFT, PnP, device alignment, rig BA, floor "
                    "points): anchors spread over the clip with their floor-point pair frames; every frame's pose "
                    "still comes from its VIO (this project, issue 15: cost flat in frames; 0: every frame)")
    localize_ego: bool = Field(_DEFAULTS.localize_ego, description="sfm: localize every RGB frame by PnP against the exo model "
                               "instead of mapping it (this project: 256 px fisheye frames fail incremental mapping)")
    ego_in_sfm: bool = Field(_DEFAULTS.ego_in_sfm, description="sfm: also give every ego_frame_step-th RGB frame to incremental "
                             "mapping (this project; off: measured no gain)")
    ego_pnp_max_error_px: float = Field(_DEFAULTS.ego_pnp_max_error_px, description="PnP RANSAC gate in px (this project: COLMAP's 12 px is for "
                                        "Mpx photos, RGB is 256 px)")
    ego_pnp_min_inliers: int = Field(_DEFAULTS.ego_pnp_min_inliers, description="PnP inliers for an RGB frame to count as registered "
                                     "(this project)")
    ego_refine_gate_px: float = Field(_DEFAULTS.ego_refine_gate_px, description="matches within this reprojection error enter the joint "
                                      "VIO->SfM fit of each device (this project)")
    rig_bundle_adjustment: bool = Field(_DEFAULTS.rig_bundle_adjustment, description="localized: one BA of exo poses, points and every "
                                        "device's VIO similarity (this project: exo 3.1 -> 2.2 cm)")
    ba_gravity_metric_vio: bool = Field(_DEFAULTS.ba_gravity_metric_vio, description="rig BA: each device's VIO world enters by yaw + "
                                        "translation only (Aria VIO is z up and metric; docs/camera-poses.md)")
    ba_merge_exo_frames: bool = Field(_DEFAULTS.ba_merge_exo_frames, description="rig BA: one observation per (exo camera, point), the "
                                      "median of its frames (docs/camera-poses.md)")
    ba_ring_points: bool = Field(_DEFAULTS.ba_ring_points, description="rig BA: + points inside the camera ring triangulated from the "
                                 "RGB frames and found in the exo images, then a second BA (this project, "
                                 "eh_core.calibration.floor_points; docs/camera-poses.md: exo 0.24 -> 0.09 deg on fencing_s02)")
    ba_ring_max_nfev: int = Field(_DEFAULTS.ba_ring_max_nfev, description="ba_ring_points: evaluations per round of the second BA "
                                  "(this project: 10 leaves fencing_s02 3 mm less converged)")
    ba_analytic_jacobian: bool = Field(_DEFAULTS.ba_analytic_jacobian, description="rig BA: the chain-rule Jacobian "
                                       "instead of finite differences (this project; docs/performance.md)")
    ba_floor_rounds: int = Field(_DEFAULTS.ba_floor_rounds, description="ba_ring_points: most rounds of (find the "
                                 "floor points under the current poses, rig BA); they stop earlier when the exo "
                                 "poses stop moving (this project, docs/camera-poses.md)")
    ground_max_below_fraction: float = Field(_DEFAULTS.ground_max_below_fraction, description="the ground supports the scene: planes with more "
                                             "than this fraction of the points more than ground_threshold_m below "
                                             "them are rejected (this project: SfM outliers are 0.2-0.8% below the "
                                             "floor on the sample clips; a band at 0.9 m has ~10% below it)")
    exo_face_resection: bool = Field(_DEFAULTS.exo_face_resection, description="after the rig BA, move each exo camera "
                                     "along its SIFT valley to where the wearers' face keypoints put it, the devices "
                                     "held (this project, eh_core.calibration.face_resection; docs/camera-poses.md)")
    min_inlier_ratio: float = Field(_DEFAULTS.min_inlier_ratio, description="fewest RANSAC inliers per device, fraction (this project)")
    ground_threshold_m: float = Field(_DEFAULTS.ground_threshold_m, description="ground inlier distance, official code (max_dist=0.1)")
    ground_iterations: int = Field(_DEFAULTS.ground_iterations, description="plane RANSAC hypotheses (docs/camera-poses.md)")
    ground_max_tilt_deg: float = Field(_DEFAULTS.ground_max_tilt_deg, description="ground normal within this of VIO up (this project)")
    ground_min_inliers: int = Field(_DEFAULTS.ground_min_inliers, description="fewest ground points (this project: the support rule, not "
                                    "the count, rejects wrong planes; a 12-frame, 4-exo test clip has 48 floor points)")
    head_min_height_m: float = Field(HEAD_HEIGHT_MIN_M, description="lowest possible head (eye) height: a wearer "
                                     "lying on the floor (eh_core.human_limits, docs/checks.md)")
    head_max_height_m: float = Field(HEAD_HEIGHT_MAX_M, description="highest possible head (eye) height: the "
                                     "tallest participant's plus the highest jump (eh_core.human_limits)")
    reprojection_warn_px: float = Field(1.5, description="WARN above this mean reprojection error "
                                        "(the bar for real photos)")
    reprojection_error_px: float = Field(4.0, description="ERROR above this mean reprojection error (this project)")
    inlier_ratio_warn: float = Field(0.8, description="WARN when a device's inlier ratio is below this (this project)")
    accuracy_rotation_deg: float = Field(0.2, description="gt check: median exo rotation error (acceptance bar)")
    accuracy_position_m: float = Field(0.02, description="gt check: median exo position error (acceptance bar)")
    accuracy_ego_rotation_deg: float = Field(0.5, description="gt check: worst ego rotation error (acceptance bar)")
    accuracy_ego_position_m: float = Field(0.03, description="gt check: worst ego position error (acceptance bar)")
    device_scale_warn_m: float = Field(0.02, description="WARN when the devices' VIO -> world scales disagree "
                                       "by more than this across the rig (largest |scale - 1| x rig radius; VIO "
                                       "is metric; this project: the exo position bar, docs/camera-poses.md)")
    face_error_warn_sigmas: float = Field(1.5, description="WARN when an exo camera's median face-keypoint error "
                                          "(the wearers' faces under the poses, in expected errors) exceeds this "
                                          "(1.18 at the noise level; this project: 1.27 at worst on the sample clips' "
                                          "gt, 3.2 for fencing_s02's 10 cm camera, docs/camera-poses.md)")
    accuracy_ground_m: float = Field(0.03, description="gt check: ground_height_error_m, the estimated ground's "
                                     "median height above gt's floor (this project: ~2 cm wanted; 1.1 / 0.6 cm "
                                     "measured on the sample clips)")

    def settings(self) -> CameraPosesSettings:
        """The solve's settings; a field that is neither a settings field nor a check threshold is
        refused (it would otherwise be dropped without a word)."""
        names = {f.name for f in dataclasses.fields(CameraPosesSettings)}
        values = self.model_dump()
        unknown = sorted(set(values) - names - set(CHECK_FIELDS))
        if unknown:
            raise ValueError(f"{type(self).__name__}: {unknown} are not CameraPosesSettings fields nor check thresholds")
        return CameraPosesSettings(**{k: v for k, v in values.items() if k in names})


_SPECS = [
    dg.AssetCheckSpec(CHECK_REPROJECTION, asset=ASSET, description="mean SfM reprojection error: WARN / ERROR "
                      "above the Config thresholds"),
    dg.AssetCheckSpec(CHECK_EXO_REGISTERED, asset=ASSET, description="every exo camera has a pose (ERROR, names "
                      "the missing ones)"),
    dg.AssetCheckSpec(CHECK_DEVICES_ALIGNED, asset=ASSET, description="every Aria device aligned with enough "
                      "registered frames and inliers"),
    dg.AssetCheckSpec(CHECK_HEAD_HEIGHTS, asset=ASSET, description="wearers' heads at plausible heights above "
                      "the fitted ground (ERROR: a wrong ground plane)"),
    dg.AssetCheckSpec(CHECK_DEVICE_SCALES, asset=ASSET, description="gt-free: every device's VIO -> world "
                      "scale is 1 (VIO is metric); WARN when the disagreement across the rig exceeds the Config "
                      "bar (a rig in a wrong basin, docs/camera-poses.md)"),
    dg.AssetCheckSpec(CHECK_WEARER_FACES, asset=ASSET, description="gt-free: the wearers' face keypoints in "
                      "each exo camera agree with its pose and the glasses' VIO trajectories; WARN above the "
                      "Config bar (a camera off the wearers, docs/camera-poses.md)"),
    dg.AssetCheckSpec(CHECK_ACCURACY, asset=ASSET, description="with gt/: rotation / position errors after a "
                      "rig similarity alignment and the ground's height error (WARN above the acceptance bars)"),
    dg.AssetCheckSpec(CHECK_ALIGNMENT_FILES, asset=ASSET, description="where colmap/workplace holds the release's "
                      "colmap_from_aria_transforms.pkl (used for the devices): how far our own alignment lands from "
                      "it, metres of each device's RGB centres (WARN above 5 cm)"),
]


@clip_asset(code_version="4", kinds={"pycolmap"}, check_specs=_SPECS, retry_policy=HEAVY_RETRY)  # 4: the exo cameras resected onto the wearers' faces
def camera_poses(context: dg.AssetExecutionContext, config: CameraPosesConfig, clip_manifest: ClipManifest):
    """Exo cameras by pycolmap SfM (exo frames + a subsample of ego RGB, known intrinsics held
    fixed), each Aria device's VIO aligned into it by RANSAC Umeyama, the world in the first
    device's VIO frame (metric, z up), the ground plane fitted to the SfM points at z = 0; every
    ego stream per frame from its aligned VIO. Uses a solved colmap/workplace when present."""
    settings = dataclasses.replace(config.settings(), scratch_root=_scratch_root(context))
    with counting() as native_log:  # pycolmap's glog lines, logged at $EH_CERES_LOG_LEVEL (default DEBUG)
        poses, report = solve_camera_poses_with_report(clip_manifest, settings)
    rows = [(d, len(report.ego_images[d]), len(report.registered_ego[d]), report.device_inliers[d],
             f"{poses.devices[d]['inlier_ratio']:.2f}", f"{report.device_scale[d]:.4f}")
            for d in poses.devices]
    metadata = {
        "source": poses.source,
        # exo-only: the capture's own calibration was taken, nothing solved (eh_core.calibration.known)
        "calibration": "given (colmap/workplace)" if poses.source == KNOWN_CALIBRATION else "solved",
        "vio_source": report.vio_source,
        "exo_registered": len(report.registered_exo),
        "exo_cameras": len(report.exo_cameras),
        "ego_frames_registered": sum(len(v) for v in report.registered_ego.values()),
        "ego_frames_given": sum(len(v) for v in report.ego_images.values()),
        "exo_reprojection_error_px": _num(poses.exo_reprojection_error_px),
        "points3D": report.num_points3D,
        "ground_inliers": report.ground_inliers,
        "ground_tilt_deg": _num(report.ground_tilt_deg),
        "head_height_median_m": _num(report.head_height_median_m),
        # VIO is metric, so every device's VIO -> world scale should be 1: the largest departure is a
        # gt-free sign of a rig sitting in a wrong basin (docs/camera-poses.md, "Known limitation").
        "device_scale_deviation_max": _num(max((abs(s - 1.0) for s in report.device_scale.values()), default=0.0)),
        "device_table": markdown_table(("device", "rgb frames in SfM", "registered", "inliers", "inlier ratio",
                                        "scale VIO->world"), rows),
        # how far the faces moved the exo cameras from the SIFT solve: a gt-free size of its valley
        **{f"face_resection_{k}": _num(v) for k, v in report.face_resection.items()
           if k in ("shift_m_max", "turn_deg_max")},
        "face_resection_cameras_kept": ", ".join(report.face_resection.get("cameras_kept", [])) or "-",
        **{f"seconds_{k}": float(v) for k, v in report.seconds.items()},
        **native_log.as_metadata(),
    }
    yield dg.Output(poses, metadata=metadata)
    yield from _checks(poses, report, config, clip_manifest)


def _scratch_root(context: dg.AssetExecutionContext) -> str | None:
    """``<storage root>/.scratch`` when the products go to the project's IO manager (SfM's
    workspace then lives beside the products, and a killed run's is removed at the next run);
    else None (the system temp folder)."""
    io_manager = getattr(context.resources, PRODUCT_IO_MANAGER_KEY, None)
    if isinstance(io_manager, ProductIOManager) and not io_manager.storage.is_url():  # an object store: temp
        return str(io_manager.storage.resolved() / SCRATCH_FOLDER)
    return None


def _checks(poses: CameraPoses, report, config: CameraPosesConfig, manifest: ClipManifest):
    if poses.source == KNOWN_CALIBRATION:
        yield from _known_calibration_checks(poses, config, manifest)
        return
    error = poses.exo_reprojection_error_px
    severe = not math.isfinite(error) or error > config.reprojection_error_px
    # WARN above reprojection_warn_px, ERROR (the bar in error_px) above reprojection_error_px.
    yield bar_check(
        CHECK_REPROJECTION, Bar("exo_reprojection_error_px", _num(error), "<=", config.reprojection_warn_px),
        asset_key=ASSET, severity=dg.AssetCheckSeverity.ERROR if severe else dg.AssetCheckSeverity.WARN,
        metadata={"error_px": config.reprojection_error_px})
    missing = [c for c in manifest.exo_cameras if c not in poses.views()]
    yield bar_check(
        CHECK_EXO_REGISTERED, Bar("exo_missing", len(missing), "<=", 0), asset_key=ASSET,
        severity=dg.AssetCheckSeverity.ERROR,
        description=("missing exo cameras: " + ", ".join(missing)) if missing else "every exo camera registered",
        metadata={"registered": len(manifest.exo_cameras) - len(missing), "missing": ", ".join(missing) or "-"})
    weak = {d: i["inlier_ratio"] for d, i in poses.devices.items() if i["inlier_ratio"] < config.inlier_ratio_warn}
    ratios = [float(i["inlier_ratio"]) for i in poses.devices.values()]
    yield bar_check(
        CHECK_DEVICES_ALIGNED, Bar("inlier_ratio_min", min(ratios) if ratios else float("nan"), ">=",
                                   config.inlier_ratio_warn),
        asset_key=ASSET, severity=dg.AssetCheckSeverity.WARN,  # below min_inlier_ratio the solve itself fails
        description=("low inlier ratio: " + ", ".join(f"{d} {r:.2f}" for d, r in weak.items())) if weak
        else f"{len(poses.devices)} devices aligned",
        metadata={f"{d}_inlier_ratio": float(i["inlier_ratio"]) for d, i in poses.devices.items()}
        | {f"{d}_registered_frames": int(i["registered_frames"]) for d, i in poses.devices.items()})
    yield bar_check(
        CHECK_HEAD_HEIGHTS, Bar("head_height_min_m", _num(report.head_height_min_m), ">=", config.head_min_height_m),
        Bar("head_height_max_m", _num(report.head_height_max_m), "<=", config.head_max_height_m),
        asset_key=ASSET, severity=dg.AssetCheckSeverity.ERROR, description=report.head_check_message,
        metadata={"head_height_median_m": _num(report.head_height_median_m)})
    yield device_scale_check(report, config.device_scale_warn_m)
    yield wearer_faces_check(report, config.face_error_warn_sigmas)
    yield _accuracy_check(poses, config, manifest)
    yield _alignment_files_check(report)


def wearer_faces_check(report, warn_sigmas: float) -> dg.AssetCheckResult:
    """WARN when the wearers' face keypoints in some exo camera disagree with the poses
    (``eh_core.calibration.wearer_faces.face_agreement``): a gt-free, per-camera sign of a camera
    off the wearers' VIO trajectories. Not measured without ``estimates/keypoints2d.parquet``."""
    figures = report.face_agreement
    cameras = per_camera(figures)
    if not cameras:
        return not_measured(CHECK_WEARER_FACES, "no face keypoints of the wearers in the exo views "
                            "(estimates/keypoints2d.parquet)", asset_key=ASSET)
    worst = max(cameras, key=cameras.get)
    return bar_check(
        CHECK_WEARER_FACES, Bar("face_error_median_sigmas_worst", _num(cameras[worst]), "<=", warn_sigmas),
        asset_key=ASSET, severity=dg.AssetCheckSeverity.WARN,
        description=f"{worst}: the wearers' faces {cameras[worst]:.2f} expected errors off (median); "
                    f"all cameras {figures['face_error_median_sigmas']:.2f}",
        metadata={"face_observations": int(figures["face_observations"]),
                  "face_error_median_sigmas": _num(figures["face_error_median_sigmas"]),
                  **{f"{c}_face_error_median_sigmas": _num(v) for c, v in cameras.items()}})


def _alignment_files_check(report) -> dg.AssetCheckResult:
    from eh_core.calibration.release_alignment import AGREEMENT_POSITION_M

    files = report.alignment_files
    if not files:
        return not_measured(CHECK_ALIGNMENT_FILES, "no alignment files in colmap/workplace", asset_key=ASSET)
    figures = files["devices"]
    if not figures:
        return not_measured(CHECK_ALIGNMENT_FILES, f"files used; our own alignment failed: "
                            f"{files['our_alignment_error']}", asset_key=ASSET)
    worst = max(f["position_error_m_max"] for f in figures.values())
    return bar_check(
        CHECK_ALIGNMENT_FILES, Bar("position_error_m_max", _num(worst), "<=", AGREEMENT_POSITION_M),
        asset_key=ASSET, severity=dg.AssetCheckSeverity.WARN,
        description=f"devices aligned by the release's files (anchor {files['anchor']}); ours lands "
                    f"{worst * 100:.1f} cm from them at worst",
        metadata={f"{d}_{k}": _num(v) for d, f in figures.items() for k, v in f.items()})


def _known_calibration_checks(poses: CameraPoses, config: CameraPosesConfig, manifest: ClipManifest):
    """An exo-only capture's poses are its given calibration: nothing was solved or aligned."""
    why = "known calibration (colmap/workplace), no SfM / no Aria device"
    yield not_measured(CHECK_REPROJECTION, why, asset_key=ASSET)
    missing = [c for c in manifest.exo_cameras if c not in poses.views()]
    yield bar_check(CHECK_EXO_REGISTERED, Bar("exo_missing", len(missing), "<=", 0), asset_key=ASSET,
                    severity=dg.AssetCheckSeverity.ERROR, description=f"{len(poses.views())} exo cameras calibrated")
    yield not_measured(CHECK_DEVICES_ALIGNED, "no Aria device", asset_key=ASSET)
    yield not_measured(CHECK_HEAD_HEIGHTS, "no wearers", asset_key=ASSET)
    yield not_measured(CHECK_DEVICE_SCALES, "no Aria device", asset_key=ASSET)
    yield not_measured(CHECK_WEARER_FACES, "no Aria device", asset_key=ASSET)
    yield _accuracy_check(poses, config, manifest)
    yield not_measured(CHECK_ALIGNMENT_FILES, "no Aria device", asset_key=ASSET)


def device_scale_check(report, warn_m: float) -> dg.AssetCheckResult:
    """WARN when the devices' VIO worlds disagree on scale by more than ``warn_m`` across the rig
    (``eh_core.calibration.solve.device_scale_inconsistency_m``): a gt-free sign of a wrong basin."""
    scales = report.device_scale
    worst = max(scales, key=lambda d: abs(scales[d] - 1.0)) if scales else "-"
    figure = device_scale_inconsistency_m(scales, report.rig_radius_m) if scales else 0.0
    ba = report.bundle_adjustment
    return bar_check(
        CHECK_DEVICE_SCALES, Bar("device_scale_inconsistency_m", _num(figure), "<=", warn_m), asset_key=ASSET,
        severity=dg.AssetCheckSeverity.WARN,
        description=(f"{worst}: VIO -> world scale {scales[worst]:.4f} over a {report.rig_radius_m:.2f} m rig"
                     if scales else "no device"),
        metadata={"device_scale_deviation_max": _num(max((abs(s - 1.0) for s in scales.values()), default=0.0)),
                  "rig_radius_m": _num(report.rig_radius_m),
                  **{f"{d}_scale": _num(v) for d, v in scales.items()},
                  **{f"floor_{k}": (_num(ba[f"ring_{k}"]) if k != "converged" else bool(ba[f"ring_{k}"]))
                     for k in ("rounds", "last_motion_deg", "last_motion_m", "converged") if f"ring_{k}" in ba}})


def _accuracy_check(poses: CameraPoses, config: CameraPosesConfig, manifest: ClipManifest) -> dg.AssetCheckResult:
    if not manifest.has_gt:
        return not_measured(CHECK_ACCURACY, "no gt/", asset_key=ASSET, has_gt=False)
    from eh_core.evaluation.camera_poses import evaluate_camera_poses

    scores = evaluate_camera_poses(poses, Path(manifest.root))
    bars = {"camera_rotation_error_deg_median": config.accuracy_rotation_deg,
            "camera_position_error_m_median": config.accuracy_position_m,
            "ego_rotation_error_deg_max": config.accuracy_ego_rotation_deg,
            "ego_position_error_m_max": config.accuracy_ego_position_m,
            "ground_height_error_m": config.accuracy_ground_m}
    failed = [k for k, bar in bars.items() if not scores[k] <= bar]
    # An evaluation against gt/ (docs/checks.md): WARN, it grades the method, not the user's capture.
    return bar_check(
        CHECK_ACCURACY, *(Bar(k, _num(scores[k]), "<=", bar) for k, bar in bars.items()), asset_key=ASSET,
        severity=dg.AssetCheckSeverity.WARN,
        description=("above the bar: " + ", ".join(failed)) if failed else "within the acceptance bars",
        metadata={"has_gt": True, **{k: _num(v) for k, v in scores.items() if k not in bars}})


def _num(value: float) -> float:
    """A plain float for Dagster metadata (numpy floats are not accepted); NaN / inf stay as they are."""
    return float(value)
