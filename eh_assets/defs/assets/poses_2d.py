"""``poses_2d``: COCO-17 keypoints top-down inside every visible boxes_2d box of the exo and ego
RGB views, cleaned by the official rules (paper sec. 3, 2D pose)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.


import dagster as dg
import numpy as np
from pydantic import Field

from eh_assets.defs.executors import HEAVY_RETRY
from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check
from eh_assets.defs.metadata import add_thumbnail
from eh_core.boxes import Boxes2D
from eh_core.capture import ClipManifest
from eh_core.pose2d import CleaningSettings, OnnxTopDownEstimator, PoseEstimator2D, SimulatedPoseEstimator, TopDownSettings
from eh_core.blazepose import BlazePoseSettings
from eh_core.estimator_choice import resolve_choice
from eh_core.pose2d.blazepose import BlazePoseEstimator, BlazePoseEstimatorSettings
from eh_core.poses import estimate_poses_2d, skeleton_thumbnail

CHECK_KEPT = "kept_fraction"
_CLEAN = CleaningSettings()


class Poses2DConfig(dg.Config):
    estimator: str = Field("auto", description="'simulated': the clip's estimates/keypoints2d.parquet; 'blazepose': "
                           "the shipped BlazePose (eh models install); 'onnx': an HRNet / RTMPose ONNX model "
                           "(onnx_model_path); 'auto': simulated where the clip has estimates/, else blazepose.")
    blazepose_alignment: str = Field("detector", description="BlazePose crop: 'detector' (rotated by the detector's "
                                     "hip -> head axis, MediaPipe's) or 'box' (axis-aligned on the box).")
    model_dir: str = Field("", description="Folder of the shipped model files (empty: $EH_MODEL_DIR, else ~/.cache/egohumans/models).")
    onnx_model_path: str = Field("", description="Top-down ONNX file for estimator='onnx'.")
    onnx_output: str = Field("auto", description="'heatmap' (HRNet), 'simcc' (RTMPose) or 'auto' (by output count).")
    flip_test: bool = Field(False, description="Average with the mirrored crop (HRNet / mmpose flip test).")
    min_confidence: float = Field(_CLEAN.min_confidence, description="Keypoint threshold, exo views (official: 0.5).")
    min_confidence_ego: float = Field(_CLEAN.min_confidence_ego, description="Keypoint threshold, ego RGB (official: 0.2).")
    max_few_keypoints: int = Field(_CLEAN.max_few_keypoints, description="Drop a person-view with this many confident keypoints or fewer (official: 5).")
    duplicate_oks: float = Field(_CLEAN.duplicate_oks, description="Two poses of one image above this OKS: both dropped (official: 0.8).")
    min_kept_fraction: float = Field(0.7, description="Check (WARN): fraction of person-views that survive cleaning.")


def _estimator(config: Poses2DConfig, manifest: ClipManifest) -> PoseEstimator2D:
    choice = resolve_choice(config.estimator, manifest.root, "poses_2d")
    if choice == "simulated":
        return SimulatedPoseEstimator()
    if choice == "blazepose":
        return BlazePoseEstimator(BlazePoseEstimatorSettings(alignment=config.blazepose_alignment),
                                  BlazePoseSettings(flip_test=config.flip_test), model_dir=config.model_dir or None)
    return OnnxTopDownEstimator(config.onnx_model_path, TopDownSettings(output=config.onnx_output,
                                                                       flip_test=config.flip_test))


@clip_asset(
    code_version="2", kinds={"onnx"}, retry_policy=HEAVY_RETRY,
    check_specs=[dg.AssetCheckSpec(CHECK_KEPT, asset="poses_2d",
                                   description="Fraction of person-views kept by the cleaning rules.")],
)
def poses_2d(context: dg.AssetExecutionContext, config: Poses2DConfig, clip_manifest: ClipManifest,
             boxes_2d: Boxes2D):
    """A top-down COCO-17 estimator in each visible box, then confidence threshold, too-few-keypoints
    and duplicate (OKS) cleaning."""
    settings = CleaningSettings(min_confidence=config.min_confidence, min_confidence_ego=config.min_confidence_ego,
                                max_few_keypoints=config.max_few_keypoints, duplicate_oks=config.duplicate_oks)
    poses = estimate_poses_2d(clip_manifest, boxes_2d, _estimator(config, clip_manifest), settings)
    kept = float(poses.kept.mean()) if poses.num_rows else 0.0
    reasons, counts = np.unique(poses.reason[~poses.kept], return_counts=True)
    metadata: dict[str, object] = {
        "person_views": poses.num_rows, "kept": int(poses.kept.sum()), "kept_fraction": kept,
        "estimator": poses.estimator, **{f"dropped_{r}": int(c) for r, c in zip(reasons, counts)},
        "confident_keypoints_mean": float(poses.confident[poses.kept].sum(1).mean()) if poses.kept.any() else 0.0,
    }
    add_thumbnail(context, metadata, "poses", lambda: skeleton_thumbnail(clip_manifest, poses))
    yield dg.Output(poses, metadata=metadata)
    yield bar_check(CHECK_KEPT, Bar("kept_fraction", kept, ">=", config.min_kept_fraction),
                    severity=dg.AssetCheckSeverity.WARN)
