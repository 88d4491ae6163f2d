"""``poses_3d_refined``: eq. 1 (limb, symmetry, temporal, regularisation) per person over the
whole clip (paper sec. 3, 3D human pose)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

from pathlib import Path

import dagster as dg
from pydantic import Field

from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.evaluation.camera_poses import world_to_ground_truth
from eh_core.evaluation.poses import evaluate_poses_3d_refined
from eh_core.pose_refinement import RefinementWeights
from eh_core.poses import Poses3D, refine_poses, refinement_statistics

CHECK_LIMB_COV = "limb_length_cov"
CHECK_CHANGE = "change_vs_poses_3d"
_W = RefinementWeights()


class Poses3DRefinedConfig(dg.Config):
    limb: float = Field(_W.limb, description="Constant limb length weight (eh_core.pose_refinement: tuned 100).")
    symmetry: float = Field(_W.symmetry, description="Left/right symmetry weight (tuned 10).")
    temporal: float = Field(_W.temporal, description=(
        "Temporal smoothness weight on the time derivative of order temporal_order, in time units of "
        "0.05 s so independent of the frame rate (eh_core.pose_refinement): tuned 0.5 for acceleration on "
        "the 20 fps sample clips (noise-aware triangulation); the official code uses 1 on velocity per 20 fps frame."))
    temporal_order: int = Field(2, description="2: penalise acceleration (default, tuned); 1: velocity, as the official code.")
    regularisation: float = Field(_W.regularisation, description="Data term weight (official 1).")
    weigh_by_uncertainty: bool = Field(True, description=(
        "Each joint's data term weighs as its precision (poses_3d's uncertainty_m over the track's median); "
        "False: every valid joint alike, as the official code."))
    max_limb_cov: float = Field(0.05, description="Check (WARN): largest per-limb coefficient of variation over the clip.")
    max_mean_change_m: float = Field(0.1, description="Check (WARN): mean joint displacement against poses_3d, metres.")


@clip_asset(
    code_version="4", kinds={"scipy"},  # 4: temporal weight 0.5 (3: precision-weighted data term)
    check_specs=[
        dg.AssetCheckSpec(CHECK_LIMB_COV, asset="poses_3d_refined", description="Per-limb length CoV over the clip."),
        dg.AssetCheckSpec(CHECK_CHANGE, asset="poses_3d_refined", description="Mean joint change against poses_3d."),
    ],
)
def poses_3d_refined(context: dg.AssetExecutionContext, config: Poses3DRefinedConfig, clip_manifest: ClipManifest,
                     camera_poses: CameraPoses, poses_3d: Poses3D):
    """One sparse least-squares problem per person track (eq. 1)."""
    weights = RefinementWeights(limb=config.limb, symmetry=config.symmetry, temporal=config.temporal,
                                regularisation=config.regularisation)
    refined = refine_poses(poses_3d, weights, temporal_order=config.temporal_order, fps=clip_manifest.fps,
                           weigh_by_uncertainty=config.weigh_by_uncertainty)
    stats = refinement_statistics(poses_3d, refined)
    max_cov, mean_change = stats["limb_cov_max"], stats["change_m_mean"]
    metadata: dict[str, object] = {
        "rows": refined.num_rows, "persons": len(refined.reports), **stats,
        "converged": all(r["success"] for r in refined.reports.values()),
    }
    if clip_manifest.has_gt:
        gt_dir = Path(clip_manifest.root)  # camera_poses: only to compare with gt in gt's world
        figures = evaluate_poses_3d_refined(refined, gt_dir, world_to_ground_truth(camera_poses, gt_dir))
        metadata.update({f"gt_{k}": float(v) for k, v in figures.items()})
    yield dg.Output(refined, metadata=metadata)
    yield bar_check(CHECK_LIMB_COV, Bar("limb_cov_max", max_cov, "<=", config.max_limb_cov),
                    severity=dg.AssetCheckSeverity.WARN)
    yield bar_check(CHECK_CHANGE, Bar("change_m_mean", mean_change, "<=", config.max_mean_change_m),
                    severity=dg.AssetCheckSeverity.WARN)
