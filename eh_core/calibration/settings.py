"""Settings of the camera-pose solve (``eh_core.calibration.solve``) and their checks."""

from __future__ import annotations

import dataclasses

from eh_core.calibration.localization import LocalizationSettings
from eh_core.human_limits import HEAD_HEIGHT_MAX_M, HEAD_HEIGHT_MIN_M

SOURCES = ("auto", "sfm", "colmap_workplace")
VIO_SOURCES = ("auto", "calib", "mps")


class CameraPosesError(RuntimeError):
    """The poses of a clip cannot be solved (bad settings, missing inputs); names the cause."""


SFM_SCRATCH_PREFIX = "eh-sfm-"  # a killed run's folder is found by this prefix and its pid


@dataclasses.dataclass(frozen=True)
class CameraPosesSettings:
    """Settings of :func:`eh_core.calibration.solve.solve_camera_poses`; the asset's Config takes
    its defaults from here (the defaults' sources are in its descriptions)."""

    source: str = "auto"
    """auto: colmap/workplace when the capture has one, else sfm; sfm; colmap_workplace (captures
    with a solved workplace use it)."""
    vio_source: str = "auto"
    """auto: MPS closed_loop_trajectory.csv when present, else the per-frame calib files; calib;
    mps."""
    exo_frames_per_camera: int = 4
    """frames of each static exo camera given to SfM, spread in time (this project: the people
    moving give more points; 1 frame measured 3.1 cm exo error, 4 frames 2.2 cm,
    docs/camera-poses.md)."""
    ego_frame_step: int = 2
    """every k-th ego RGB frame goes to SfM (this project: 10 Hz of 20)."""
    ego_max_frames_per_device: int = 60
    """cap on RGB frames per device in SfM (this project)."""
    refine_intrinsics: bool = False
    """refine the known intrinsics in BA (off: held fixed)."""
    require_all_exo: bool = True
    """fail when an exo camera is not registered (this project: no silently missing camera); False
    leaves it out and fails the check."""
    sfm_max_num_features: int = 8192
    """SIFT features per image (COLMAP default)."""
    sfm_max_image_size: int = 3200
    """longest side for SIFT (COLMAP default)."""
    sfm_first_octave: int = -1
    """SIFT first octave (COLMAP default)."""
    sfm_matcher: str = "exhaustive"
    """exhaustive | sequential (COLMAP default exhaustive)."""
    sfm_num_threads: int = 1
    """CPU threads of SfM: SIFT, matching, mapping (this project: 1 is deterministic; 2 moved exo
    poses by cm between runs)."""
    localization_num_threads: int = 2
    """CPU threads of the RGB frames' SIFT (this project's 2-core machines; deterministic)."""
    sfm_peak_threshold: float = 0.02 / 3
    """SIFT peak threshold of exo and RGB frames (COLMAP default)."""
    sfm_guided_matching: bool = False
    """Re-match each verified pair under its two-view geometry (SfmSettings.guided_matching)."""
    sfm_seed: int = 0
    """Seed of COLMAP's RANSAC and mapper and of the PnP RANSAC, for repeatable runs."""
    ransac_iterations: int = 500
    """official EgoHumans procrustes_alignment."""
    ransac_sample_size: int = 3
    """timestamps per sample, official EgoHumans code."""
    ransac_inlier_mse: float = 1e-3
    """per-coordinate MSE gate (m^2, SfM mapped onto VIO), official EgoHumans code."""
    min_registered_frames: int = 10
    """fewest registered RGB frames per device (this project)."""
    calibration_max_frames_per_device: int = 60
    """localized: RGB frames per device that calibrate (SIFT, PnP, the device alignment, the rig
    BA's observations, the floor points): anchors spread evenly over the clip, each with the frames
    the floor points pair it with (``FloorPointsSettings.frame_offsets``); every frame's pose still
    comes from its VIO through the device's similarity. Makes camera_poses' cost flat in frames
    (this project, issue 15: a 60-frame clip uses every frame, so its figures are unchanged;
    docs/performance.md). 0: every frame."""
    localize_ego: bool = True
    """sfm: localize every RGB frame by PnP against the exo model instead of mapping it (this
    project: 256 px fisheye frames fail incremental mapping)."""
    ego_in_sfm: bool = False
    """sfm: also give every ego_frame_step-th RGB frame to incremental mapping (this project; off:
    measured no gain)."""
    ego_pnp_max_error_px: float = 6.0
    """PnP RANSAC gate in px (this project: COLMAP's 12 px is for Mpx photos, RGB is 256 px)."""
    ego_pnp_min_inliers: int = 15
    """PnP inliers for an RGB frame to count as registered (this project)."""
    ego_refine_gate_px: float = 4.0
    """matches within this reprojection error enter the joint VIO->SfM fit of each device (this
    project)."""
    rig_bundle_adjustment: bool = True
    """localized: one BA of exo poses, points and every device's VIO similarity (this project: exo
    3.1 -> 2.2 cm)."""
    ba_gravity_metric_vio: bool = False
    """rig BA: each device's VIO world enters by yaw + translation only (Aria VIO is z up and
    metric; docs/camera-poses.md)."""
    ba_merge_exo_frames: bool = False
    """rig BA: one observation per (exo camera, point), the median of its frames
    (docs/camera-poses.md)."""
    ba_ring_points: bool = True
    """rig BA: + points inside the camera ring triangulated from the RGB frames and found in the exo
    images, then a second BA (this project, eh_core.calibration.floor_points;
    docs/camera-poses.md: exo 0.24 -> 0.09 deg on fencing_s02)."""
    ba_ring_max_nfev: int = 30
    """ba_ring_points: evaluations per round of the second BA (this project: 10 leaves fencing_s02 3
    mm less converged)."""
    ba_analytic_jacobian: bool = False
    """rig BA: the chain-rule Jacobian (eh_core.calibration.rig_ba.jacobian) instead of scipy's finite
    differences (this project; off until its figures are measured on every clip: docs/performance.md)."""
    ba_floor_rounds: int = 4
    """ba_ring_points: most rounds of (find the floor points under the current poses, rig BA) (this
    project: 1 -> 4 rounds, fencing_s02 0.445 -> 0.19 deg, tagging_s01 0.057 -> 0.045 deg;
    docs/camera-poses.md)."""
    ba_floor_gate_px: tuple = (3.0,)
    """ba_ring_points: exo search radius of the floor points per round, the last repeating (this
    project: a wide first radius, 10 px, measured no gain; docs/camera-poses.md)."""
    ba_floor_ratio_radius_px: float = 0.0
    """ba_ring_points: an exo keypoint found for a floor point must pass the ratio test against
    every other keypoint within this of the projection (0: within the search radius only; 20 px
    measured no gain)."""
    ba_floor_stop_deg: float = 0.02
    """ba_ring_points: stop the rounds when no exo camera turned more than this in a round...
    (this project: the rounds' noise floor on tagging_s01 is 0.011-0.013 deg / 2.1-2.5 mm)"""
    ba_floor_stop_m: float = 0.005
    """... and none moved more than this."""
    ba_wearer_faces: bool = False
    """ba_ring_points: each round's BA also fits the wearers' face keypoints in the exo images
    (``estimates/keypoints2d.parquet``, when the capture has it) as points rigid to their glasses
    (this project, eh_core.calibration.wearer_faces; off: on fencing_s02 it moves the rig to
    0.30 deg / 4.7 cm from 0.19 / 4.3, the SIFT data holding it; docs/camera-poses.md)."""
    exo_face_resection: bool = True
    """After the rig BA, move each exo camera along its SIFT valley (its centre free, its orientation
    keeping its SfM points' bearings) to where the wearers' face keypoints put it, the devices held
    (this project, eh_core.calibration.face_resection; needs ``estimates/keypoints2d.parquet``;
    docs/camera-poses.md, "Fifth pass")."""
    min_inlier_ratio: float = 0.5
    """fewest RANSAC inliers per device, fraction (this project)."""
    ground_threshold_m: float = 0.1
    """ground inlier distance, official code (max_dist=0.1)."""
    ground_iterations: int = 1000
    """plane RANSAC hypotheses (docs/camera-poses.md)."""
    ground_max_tilt_deg: float = 30.0
    """ground normal within this of VIO up (this project)."""
    ground_min_inliers: int = 20
    """fewest ground points (this project: the support rule, not the count, rejects wrong planes; a
    12-frame, 4-exo test clip has 48 floor points)."""
    ground_max_below_fraction: float = 0.02
    """the ground supports the scene: planes with more than this fraction of the points more than
    ground_threshold_m below them are rejected (this project: SfM outliers are 0.2-0.8% below the
    floor on the sample clips; a band at 0.9 m has ~10% below it)."""
    head_min_height_m: float = HEAD_HEIGHT_MIN_M
    """lowest possible head (eye) height: a wearer lying on the floor (``eh_core.human_limits``)."""
    head_max_height_m: float = HEAD_HEIGHT_MAX_M
    """highest possible head (eye) height: the tallest participant's eyes plus the highest jump."""
    mps_time_tolerance_us: int = 1000
    """MPS: a frame takes the nearest trajectory pose within this (1 ms: Aria's VIO is 1 kHz)."""
    work_dir: str | None = None
    """SfM scratch folder; None: a temporary folder, removed after."""
    scratch_root: str | None = None
    """where that temporary folder goes (``eh_core.scratch``: removed on exit, a killed run's at the
    next start); None: the system temp folder. The asset puts it under the storage root."""
    colmap_workplace_dir: str | None = None
    """solved text model to use; None: CAPTURE/colmap/workplace."""


def check_settings(config: CameraPosesSettings) -> None:
    """Raises CameraPosesError naming the first setting out of its range."""
    if config.source not in SOURCES:
        raise CameraPosesError(f"CameraPosesSettings.source {config.source!r}: expected one of {SOURCES}")
    if config.vio_source not in VIO_SOURCES:
        raise CameraPosesError(f"CameraPosesSettings.vio_source {config.vio_source!r}: expected one of {VIO_SOURCES}")
    for name in ("exo_frames_per_camera", "ego_frame_step", "ego_max_frames_per_device"):
        if getattr(config, name) < 1:
            raise CameraPosesError(f"CameraPosesSettings.{name} must be >= 1, got {getattr(config, name)}")
    if config.calibration_max_frames_per_device < 0:
        raise CameraPosesError("CameraPosesSettings.calibration_max_frames_per_device must be >= 0 (0: every "
                               f"frame), got {config.calibration_max_frames_per_device}")
    if not 0.0 <= config.ground_max_below_fraction <= 1.0:
        raise CameraPosesError("CameraPosesSettings.ground_max_below_fraction must be in [0, 1], got "
                               f"{config.ground_max_below_fraction}")


def localization_config(config: CameraPosesSettings) -> LocalizationSettings:
    """The localization settings the solve's settings imply (SIFT as for the exo images)."""
    return LocalizationSettings(max_num_features=config.sfm_max_num_features, first_octave=config.sfm_first_octave,
                              peak_threshold=config.sfm_peak_threshold,
                              num_threads=config.localization_num_threads, max_error_px=config.ego_pnp_max_error_px,
                              min_inliers=config.ego_pnp_min_inliers, refine_gate_px=config.ego_refine_gate_px,
                              seed=config.sfm_seed)
