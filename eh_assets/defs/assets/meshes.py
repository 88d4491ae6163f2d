"""``meshes``: a body model (Anny by default, SMPL from the user's files) fitted to every person
track of ``poses_3d_refined`` in three stages (paper sec. 3, Mesh recovery, eq. 2)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

import time
from pathlib import Path

import dagster as dg
import numpy as np
from pydantic import Field

from eh_assets.defs.executors import HEAVY_RETRY
from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check
from eh_assets.defs.metadata import add_thumbnail, markdown_table
from eh_assets.defs.resources import BodyModelResource
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.evaluation.camera_poses import world_to_ground_truth
from eh_core.evaluation.meshes import evaluate_meshes
from eh_core.mesh_fitting import FitSettings, FitWeights
from eh_core.meshes import fit_meshes, meshes_thumbnail
from eh_core.poses import Poses3DRefined

CHECK_FIT_ERROR = "fit_error"
CHECK_SKIPPED = "skipped_tracks"
_FIT = FitSettings()


class MeshesConfig(dg.Config):
    iters_global: int = Field(_FIT.iters_global, description="Adam steps of stage 1, global placement (eh_core.mesh_fitting: 80, enough for the loss to flatten on 600 frames).")
    iters_shape: int = Field(_FIT.iters_shape, description="Adam steps of stage 2, shape + placement (80).")
    iters_pose: int = Field(_FIT.iters_pose, description="Adam steps of stage 3, pose + placement (250).")
    min_valid_frames: int = Field(_FIT.min_valid_frames, description="A track with fewer valid frames is skipped (WARN check), not fitted (10).")
    min_joints_per_frame: int = Field(_FIT.min_joints_per_frame, description="A frame counts as valid with at least this many observed joints (6).")
    temporal_pose: float = Field(1e-8, description="Weight of the pose accelerations: FitWeights' 1e-7 / 10, since poses_3d_refined is already smoothed by eq. 1 (mesh MPJPE on tagging_s01: 3.37 cm at 1e-7, 3.27 at 1e-8, 4.09 at 1e-6; docs/meshes.md).")
    temporal_global: float = Field(1e-7, description="Weight of the orientation / translation accelerations: FitWeights' 1e-6 / 10, as temporal_pose.")
    filled_joint_weight: float = Field(0.0, description="Keypoint weight of joints poses_3d_refined only filled in (never triangulated); 0: fit to what was seen.")
    warn_fit_error_m: float = Field(0.05, description="Check: a person's mean fit error above this fails the check at WARN (5 cm: well above the 1-3 cm of a good fit to triangulated joints).")
    error_fit_error_m: float = Field(0.15, description="Check: above this the check fails at ERROR (15 cm: the body is off its skeleton; downstream would learn from garbage).")


@clip_asset(
    code_version="1", kinds={"torch"}, retry_policy=HEAVY_RETRY,
    check_specs=[
        dg.AssetCheckSpec(CHECK_FIT_ERROR, asset="meshes", description="Mean distance of each fitted body's joints to its observed 3D joints."),
        dg.AssetCheckSpec(CHECK_SKIPPED, asset="meshes", description="Person tracks with too few valid frames to fit (listed with the reason)."),
    ],
)
def meshes(context: dg.AssetExecutionContext, config: MeshesConfig, body_model: BodyModelResource,
           clip_manifest: ClipManifest, camera_poses: CameraPoses, poses_3d_refined: Poses3DRefined):
    """One three-stage body fit per person track: global placement, shape, then pose (eq. 2).
    Stores shape and per-frame parameters and joints; vertices are rebuilt on demand."""
    weights = FitWeights(temporal_pose=config.temporal_pose, temporal_global=config.temporal_global)
    fit_config = FitSettings(weights=weights, iters_global=config.iters_global, iters_shape=config.iters_shape,
                           iters_pose=config.iters_pose, min_valid_frames=config.min_valid_frames,
                           min_joints_per_frame=config.min_joints_per_frame)
    body = body_model.build()
    start = time.perf_counter()
    product, skipped = fit_meshes(poses_3d_refined, body, clip_manifest.fps, fit_config,
                                  filled_joint_weight=config.filled_joint_weight)
    seconds = time.perf_counter() - start
    errors = np.array([product.fit_error_m[str(p)] for p in product.persons()], dtype=float)
    fit_mean = float(errors.mean()) if errors.size else float("nan")
    fit_max = float(errors.max()) if errors.size else float("nan")
    metadata: dict[str, object] = {
        "model": product.model, "device": str(body.device), "persons_fitted": len(product.persons()),
        "persons_skipped": len(skipped), "rows": product.num_rows, "valid_frames": int(product.valid.sum()),
        "fit_error_m_mean": fit_mean, "fit_error_m_max": fit_max, "fit_seconds": float(seconds),
    }
    if clip_manifest.has_gt:
        gt_dir = Path(clip_manifest.root)  # camera_poses: only to compare with gt in gt's world
        figures = evaluate_meshes(product, gt_dir, world_to_ground_truth(camera_poses, gt_dir), body=body)
        metadata.update({f"gt_{k}": float(v) for k, v in figures.items()})
    add_thumbnail(context, metadata, "meshes", lambda: meshes_thumbnail(clip_manifest, camera_poses, product, body))
    yield dg.Output(product, metadata=metadata)

    # Two levels: a mediocre fit is worth a look (WARN) but still a body on its skeleton; a fit
    # far off its joints is a broken product that must not feed training (ERROR).
    worst = fit_max if errors.size else 0.0
    severity = dg.AssetCheckSeverity.ERROR if worst > config.error_fit_error_m else dg.AssetCheckSeverity.WARN
    yield bar_check(
        CHECK_FIT_ERROR, Bar("fit_error_m_max", worst, "<=", config.warn_fit_error_m), severity=severity,
        metadata={"fit_error_m_mean": fit_mean, "error_fit_error_m": config.error_fit_error_m,
                  **{f"fit_error_m_person_{p}": float(product.fit_error_m[str(p)]) for p in product.persons()}})
    yield bar_check(
        CHECK_SKIPPED, Bar("skipped", len(skipped), "<=", 0), severity=dg.AssetCheckSeverity.WARN,
        metadata={"tracks": markdown_table(["person", "valid frames", "reason"],
                                           [(p, s.num_valid_frames, s.reason) for p, s in sorted(skipped.items())]),
                  **{f"reason_person_{p}": s.reason for p, s in sorted(skipped.items())}})
