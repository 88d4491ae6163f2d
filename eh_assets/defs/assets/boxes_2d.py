"""``boxes_2d``: cylinders projected into every view, refined by a person detector, person id =
wearer id (paper sec. 3, BBox / identity association)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

from pathlib import Path

import dagster as dg
from pydantic import Field

from eh_assets.defs.executors import HEAVY_RETRY
from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check, not_measured
from eh_assets.defs.metadata import add_thumbnail
from eh_core.boxes import BoxSettings, propose_boxes, refine_boxes
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.cylinders import Cylinders
from eh_core.detection import OnnxYoloxDetector, PersonDetector, SimulatedDetector, YoloxSettings
from eh_core.detection.blazepose import BlazePoseDetector, BlazePoseDetectorSettings
from eh_core.estimator_choice import resolve_choice
from eh_core.drawing import boxes_thumbnail
from eh_core.evaluation.boxes import evaluate_boxes

CHECK_COVERAGE = "detector_coverage"
CHECK_GT_IOU = "gt_mean_iou"
CHECK_GT_ID = "gt_id_accuracy"
_DEFAULTS = BoxSettings()


class Boxes2DConfig(dg.Config):
    detector: str = Field("auto", description="'simulated': the clip's estimates/detections.parquet; 'blazepose': "
                          "the shipped BlazePose (eh models install); 'onnx': a YOLOX ONNX model (onnx_model_path); "
                          "'auto': simulated where the clip has estimates/, else blazepose.")
    blazepose_tiles: int = Field(0, description="BlazePose: also search n x n half-overlapping tiles (0: whole image only).")
    model_dir: str = Field("", description="Folder of the shipped model files (empty: $EH_MODEL_DIR, else ~/.cache/egohumans/models).")
    onnx_model_path: str = Field("", description="YOLOX ONNX file for detector='onnx'.")
    onnx_decoded: bool = Field(False, description="The ONNX export decodes boxes itself (see eh_core.detection).")
    onnx_score_threshold: float = Field(0.3, description="YOLOX demo default.")
    min_iou: float = Field(_DEFAULTS.min_iou, description="Hungarian pairs below this IoU are not matched.")
    min_area_ratio_exo: float = Field(_DEFAULTS.min_area_ratio_exo, description="Drop exo proposals smaller (area / image area).")
    min_area_ratio_ego: float = Field(_DEFAULTS.min_area_ratio_ego, description="Drop ego proposals smaller (area / image area).")
    max_aspect: float = Field(_DEFAULTS.max_aspect, description="Drop proposals whose long/short side ratio exceeds this.")
    max_occlusion: float = Field(_DEFAULTS.max_occlusion, description="Unmatched proposals hidden more are not visible.")
    min_in_image: float = Field(_DEFAULTS.min_in_image, description="Unmatched proposals less inside the image are not visible.")
    bottom_weight: float = Field(_DEFAULTS.bottom_weight, description="Refinement cost: IoU - this x |bottom edge "
                                 "difference| / proposal height (this project: separates people one behind another; "
                                 "0 = plain IoU, the official code).")
    temporal_weight: float = Field(_DEFAULTS.temporal_weight, description="Refinement cost: + this x IoU of a "
                                   "detection with the person's matched box one frame before, same view (this "
                                   "project: identity over time, docs/boxes.md; 0 = per-frame matching).")
    head_weight: float = Field(_DEFAULTS.head_weight, description="Refinement cost: - this x distance of the "
                               "wearer's glasses' projection outside a detection / the proposal's size (this project: "
                               "two people one behind the other, docs/boxes.md; 0 = off).")
    min_coverage: float = Field(0.5, description="Check (WARN): fraction of proposals a detection confirms.")
    min_gt_iou: float = Field(0.85, description="Evaluation (WARN, clips with gt/): mean IoU against GT boxes.")
    min_gt_id_accuracy: float = Field(0.99, description="Evaluation (WARN, clips with gt/): id accuracy of matched boxes.")


def _detector(config: Boxes2DConfig, manifest: ClipManifest) -> PersonDetector:
    choice = resolve_choice(config.detector, manifest.root, "boxes_2d")
    if choice == "simulated":
        return SimulatedDetector()
    if choice == "blazepose":
        return BlazePoseDetector(BlazePoseDetectorSettings(tiles=config.blazepose_tiles), model_dir=config.model_dir or None)
    return OnnxYoloxDetector(config.onnx_model_path, YoloxSettings(
        score_threshold=config.onnx_score_threshold, decoded=config.onnx_decoded))


@clip_asset(
    code_version="3", kinds={"scipy"}, retry_policy=HEAVY_RETRY,  # 3: the glasses in the matching score (head_weight)
    check_specs=[
        dg.AssetCheckSpec(CHECK_COVERAGE, asset="boxes_2d", description="Fraction of proposals matched to a detection."),
        dg.AssetCheckSpec(CHECK_GT_IOU, asset="boxes_2d", description="Mean IoU against gt/ boxes (synthetic clips)."),
        dg.AssetCheckSpec(CHECK_GT_ID, asset="boxes_2d", description="Id accuracy against gt/ boxes (synthetic clips)."),
    ],
)
def boxes_2d(context: dg.AssetExecutionContext, config: Boxes2DConfig, clip_manifest: ClipManifest,
             camera_poses: CameraPoses, cylinders: Cylinders):
    """Every cylinder projected into every exo and ego view through its own lens, clipped,
    filtered, depth-ordered, then refined by Hungarian matching (IoU) with person detections."""
    settings = BoxSettings(min_area_ratio_exo=config.min_area_ratio_exo, min_area_ratio_ego=config.min_area_ratio_ego,
                           max_aspect=config.max_aspect, min_iou=config.min_iou, max_occlusion=config.max_occlusion,
                           min_in_image=config.min_in_image, bottom_weight=config.bottom_weight)
    proposals = propose_boxes(cylinders, camera_poses, clip_manifest, settings)
    detections = _detector(config, clip_manifest).detect(clip_manifest, views=sorted(set(proposals.view.tolist())))
    boxes = refine_boxes(proposals, detections, min_iou=config.min_iou, bottom_weight=config.bottom_weight,
                         temporal_weight=config.temporal_weight, head_weight=config.head_weight)
    coverage = float(boxes.matched.mean()) if boxes.num_rows else 0.0
    metadata: dict[str, object] = {
        "proposals": boxes.num_rows, "matched": int(boxes.matched.sum()), "coverage": coverage,
        "visible": int(boxes.visible.sum()), "detections": detections.num_rows, "detector": detections.source,
        "poses_source": camera_poses.source,
    }
    scores = evaluate_boxes(boxes, Path(clip_manifest.root)) if clip_manifest.has_gt else {}
    metadata.update({f"gt_{k}": float(v) for k, v in scores.items()})
    add_thumbnail(context, metadata, "boxes", lambda: boxes_thumbnail(clip_manifest, camera_poses, cylinders, boxes))
    yield dg.Output(boxes, metadata=metadata)
    yield bar_check(CHECK_COVERAGE, Bar("coverage", coverage, ">=", config.min_coverage),
                    severity=dg.AssetCheckSeverity.WARN)
    if not scores:
        yield not_measured(CHECK_GT_IOU, "no gt/")
        yield not_measured(CHECK_GT_ID, "no gt/")
        return
    # Evaluations against gt/ (docs/checks.md): WARN, they grade the method, not the user's capture.
    yield bar_check(
        CHECK_GT_IOU, Bar("box_iou_mean", scores["box_iou_mean"], ">=", config.min_gt_iou),
        severity=dg.AssetCheckSeverity.WARN,
        metadata={"box_iou_mean_refined": scores["box_iou_mean_refined"], "box_recall": scores["box_recall"]},
    )
    yield bar_check(CHECK_GT_ID, Bar("box_id_accuracy", scores["box_id_accuracy"], ">=", config.min_gt_id_accuracy),
                    severity=dg.AssetCheckSeverity.WARN)
