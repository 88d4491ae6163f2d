"""``cylinders``: one 3D cylinder per wearer per frame (paper sec. 3, BBox / identity)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

import dagster as dg
import numpy as np
from pydantic import Field

from eh_assets.defs.assets._clip_asset import clip_asset
from eh_assets.defs.checks import Bar, bar_check
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.cylinders import DEFAULT_HEIGHT_FACTOR, DEFAULT_RADIUS_M, CylinderSettings, compute_cylinders
from eh_core.detection import SimulatedDetector
from eh_core.detection.blazepose import BlazePoseDetector, BlazePoseDetectorSettings
from eh_core.estimator_choice import resolve_choice
from eh_core.exo_persons import ExoPersonSettings, exo_person_cylinders
from eh_core.human_limits import HEAD_HEIGHT_MAX_M, SEATED_EYE_HEIGHT_MIN_M

CHECK_HEIGHTS = "plausible_heights"
CHECK_COMPLETE = "every_wearer_every_frame"


def _exo_detector(config: "CylindersConfig", manifest: ClipManifest):
    """The person detector of an exo-only capture (the same choice rule as boxes_2d's)."""
    choice = resolve_choice(config.detector, manifest.root, "cylinders")
    if choice == "simulated":
        return SimulatedDetector()
    if choice == "blazepose":
        return BlazePoseDetector(BlazePoseDetectorSettings(tiles=config.blazepose_tiles), model_dir=config.model_dir or None)
    raise ValueError("cylinders: detector 'onnx' is not wired for exo-only captures; use blazepose or simulated")


class CylindersConfig(dg.Config):
    detector: str = Field("auto", description="Exo-only captures (no wearers): the person detector whose boxes, "
                          "grouped across the calibrated views, place the cylinders (eh_core.exo_persons). 'auto': "
                          "simulated where the clip has estimates/, else the shipped blazepose.")
    blazepose_tiles: int = Field(0, description="BlazePose: also search n x n half-overlapping tiles (0: whole image only).")
    model_dir: str = Field("", description="Folder of the shipped model files (empty: $EH_MODEL_DIR, else ~/.cache/egohumans/models).")
    radius_m: float = Field(DEFAULT_RADIUS_M, description="Cylinder radius (official cfg.BBOX.ROI_CYLINDER_RADIUS = 0.3 m).")
    height_factor: float = Field(
        DEFAULT_HEIGHT_FACTOR, description="Height / head-to-ground distance (official get_cylinder_mesh padding=1.1).")
    min_height_m: float = Field(
        round(DEFAULT_HEIGHT_FACTOR * SEATED_EYE_HEIGHT_MIN_M, 3),
        description="Check (WARN): lower than height_factor x the lowest eye height of a wearer not lying down "
                    "(sitting on the floor, eh_core.human_limits: 1.1 x 0.48 m): lying, or a wrong plane.")
    max_height_m: float = Field(
        round(DEFAULT_HEIGHT_FACTOR * HEAD_HEIGHT_MAX_M, 3),
        description="Check (ERROR): higher than height_factor x the highest possible eye height (the tallest "
                    "participant's plus the highest jump, eh_core.human_limits: 1.1 x 3.09 m): wrong poses or plane.")


@clip_asset(
    code_version="1", kinds={"numpy"},
    check_specs=[
        dg.AssetCheckSpec(CHECK_HEIGHTS, asset="cylinders",
                          description="Every cylinder height within [min_height_m, max_height_m]."),
        dg.AssetCheckSpec(CHECK_COMPLETE, asset="cylinders",
                          description="A cylinder for every wearer at every frame of the clip."),
    ],
)
def cylinders(context: dg.AssetExecutionContext, config: CylindersConfig, clip_manifest: ClipManifest,
              camera_poses: CameraPoses):
    """One cylinder per wearer per frame: axis along the ground normal through the head (the Aria
    device: midpoint of its SLAM cameras), radius 0.3 m, height 1.1 x head-to-ground distance."""
    detector = ""
    if clip_manifest.wearers:
        product = compute_cylinders(camera_poses, {str(k): int(v) for k, v in clip_manifest.wearers.items()},
                                    CylinderSettings(radius_m=config.radius_m, height_factor=config.height_factor))
    else:  # exo-only capture: people found by the detector across the calibrated views
        detections = _exo_detector(config, clip_manifest).detect(clip_manifest, views=clip_manifest.exo_cameras)
        detector = detections.source
        product = exo_person_cylinders(detections, camera_poses, ExoPersonSettings(
            radius_m=config.radius_m, height_factor=config.height_factor))
    heights = product.height
    yield dg.Output(product, metadata={
        "cylinders": product.num_rows,
        "persons": int(np.unique(product.person).size),
        "height_m_min": float(heights.min()) if len(heights) else float("nan"),
        "height_m_median": float(np.median(heights)) if len(heights) else float("nan"),
        "height_m_max": float(heights.max()) if len(heights) else float("nan"),
        "poses_source": camera_poses.source,
        "from": f"detector {detector} (no wearers)" if detector else "wearers' devices",
    })
    too_high = int(np.count_nonzero(heights > config.max_height_m))
    too_low = int(np.count_nonzero(heights < config.min_height_m))
    nan = float("nan")
    yield bar_check(
        CHECK_HEIGHTS,
        Bar("height_m_max", float(heights.max()) if len(heights) else nan, "<=", config.max_height_m),
        Bar("height_m_min", float(heights.min()) if len(heights) else nan, ">=", config.min_height_m),
        # no cylinders at all fails at WARN (NaN figures): every_wearer_every_frame names the gaps
        severity=dg.AssetCheckSeverity.ERROR if too_high else dg.AssetCheckSeverity.WARN,
        metadata={"too_high": too_high, "too_low": too_low},
    )
    if not clip_manifest.wearers:
        frames_with = int(np.unique(product.frame).size)
        yield bar_check(CHECK_COMPLETE, Bar("frames_without_person", len(clip_manifest.frames) - frames_with, "<=", 0),
                        severity=dg.AssetCheckSeverity.WARN, description="exo-only: a person found at every frame",
                        metadata={"frames": len(clip_manifest.frames)})
        return
    expected = len(clip_manifest.wearers) * len(clip_manifest.frames)
    missing = sorted(
        f"{d}@{f}" for d in clip_manifest.wearers for f in clip_manifest.frames
        if not np.any((product.device == d) & (product.frame == f)))
    yield bar_check(
        CHECK_COMPLETE, Bar("missing", len(missing), "<=", 0), severity=dg.AssetCheckSeverity.WARN,
        metadata={"expected": expected, "first_missing": ", ".join(missing[:10]) or "-"},
    )
