"""``poses_3d``: RANSAC triangulation of every person, frame and joint from the cleaned 2D poses
of the exo cameras (paper sec. 3, 3D human pose)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

from pathlib import Path

import dagster as dg
import numpy as np
from pydantic import Field

from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.evaluation.camera_poses import world_to_ground_truth
from eh_core.evaluation.poses import evaluate_poses_3d
from eh_core.poses import Poses2D, TriangulationSettings, inlier_ratio, triangulate_poses

CHECK_INLIERS = "inlier_ratio"
CHECK_REPROJECTION = "reprojection_error"
_DEFAULTS = TriangulationSettings()


class Poses3DConfig(dg.Config):
    inlier_threshold_px: float = Field(_DEFAULTS.inlier_threshold_px, description="RANSAC inlier threshold, pixels (official 0.02 rad at f = 1,000 px).")
    min_views: int = Field(_DEFAULTS.min_views, description="Inlier views for a valid joint.")
    use_ego_rgb: bool = Field(False, description="Also triangulate from ego RGB views (official code: exo only).")
    weigh_by_box_scale: bool = Field(_DEFAULTS.weigh_by_box_scale, description=(
        "Refine each joint with every view's residual in units of its expected 2D error (grows with the "
        "person's box: OKS scale); False: pixels, as the official code."))
    calibration_noise_px: float = Field(_DEFAULTS.calibration_noise_px, description="The cameras' own error, added in quadrature to each keypoint's expected error, pixels.")
    inlier_threshold_sigmas: float | None = Field(_DEFAULTS.inlier_threshold_sigmas, description="An inlier is also within this many expected errors (with weigh_by_box_scale); null: pixels only.")
    fix_left_right_swaps: bool = Field(_DEFAULTS.fix_left_right_swaps, description="Mirror the 2D poses the first pass's 3D joints say are left/right swapped, then triangulate again.")
    min_inlier_ratio: float = Field(0.8, description="Check (WARN): inlier views / observed views over valid joints.")
    max_reprojection_error_px: float = Field(5.0, description="Check (WARN): median reprojection error of valid joints.")


def _nan_median(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else float("nan")


@clip_asset(
    code_version="2", kinds={"numpy"},  # 2: noise-aware (box-scale) weights and gate, left/right swaps fixed
    check_specs=[
        dg.AssetCheckSpec(CHECK_INLIERS, asset="poses_3d", description="Inlier views / observed views."),
        dg.AssetCheckSpec(CHECK_REPROJECTION, asset="poses_3d", description="Median reprojection error, pixels."),
    ],
)
def poses_3d(context: dg.AssetExecutionContext, config: Poses3DConfig, clip_manifest: ClipManifest,
             camera_poses: CameraPoses, poses_2d: Poses2D):
    """Per (person, frame, joint): the confident 2D points of every view whose box survived
    cleaning, triangulated in one RANSAC call for the whole clip."""
    settings = TriangulationSettings(
        inlier_threshold_px=config.inlier_threshold_px, min_views=config.min_views, use_ego_rgb=config.use_ego_rgb,
        weigh_by_box_scale=config.weigh_by_box_scale, calibration_noise_px=config.calibration_noise_px,
        inlier_threshold_sigmas=config.inlier_threshold_sigmas, fix_left_right_swaps=config.fix_left_right_swaps)
    poses = triangulate_poses(poses_2d, camera_poses, clip_manifest, settings)
    ratio = inlier_ratio(poses)
    errors = poses.reprojection_error_px[poses.valid]
    median_error = float(np.median(errors)) if errors.size else float("nan")
    metadata: dict[str, object] = {
        "rows": poses.num_rows, "views": len(poses.views), "valid_fraction": float(poses.valid.mean()) if poses.num_rows else 0.0,
        "inlier_ratio": ratio, "reprojection_error_px_median": median_error, "poses_source": camera_poses.source,
        "left_right_swaps": poses.left_right_swaps,
        "uncertainty_m_median": _nan_median(poses.uncertainty_m[poses.valid]),
    }
    if clip_manifest.has_gt:
        gt_dir = Path(clip_manifest.root)
        figures = evaluate_poses_3d(poses, gt_dir, world_to_ground_truth(camera_poses, gt_dir))
        metadata.update({f"gt_{k}": float(v) for k, v in figures.items()})
    yield dg.Output(poses, metadata=metadata)
    yield bar_check(CHECK_INLIERS, Bar("inlier_ratio", ratio, ">=", config.min_inlier_ratio),
                    severity=dg.AssetCheckSeverity.WARN)
    yield bar_check(CHECK_REPROJECTION,
                    Bar("reprojection_error_px_median", median_error, "<=", config.max_reprojection_error_px),
                    severity=dg.AssetCheckSeverity.WARN)
