"""``egoformer_tracks`` (per test clip: SORT, ByteTrack, SimpleBaseline (with a user-supplied depth
model), the ground-contact baseline and EgoFormer in every ego RGB view, without and with
camera-motion compensation for every tracker) and ``tracking_benchmark`` (all clips: the paper's
Table 1, one row per tracker and setting) — paper sec. 5."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

import dataclasses
from pathlib import Path

import dagster as dg
from pydantic import Field

from eh_assets.defs.assets._clip_asset import OWNERS, PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.checks import Bar, bar_check, not_measured
from eh_assets.cli.instance import GPU_POOL
from eh_assets.defs.partitions import clips_partitions
from eh_assets.progress import timed
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.capture.estimates import read_detections
from eh_core.tracking.ego import (
    DISPLAY_NAMES,
    SETTINGS,
    EgoTracks,
    EgoTrackingConfig,
    GroundTruthRule,
    TrackingBenchmark,
    benchmark_markdown,
    combine_ego_tracks,
    empty_ego_tracks,
    evaluate_ego_tracks,
    has_ego_ground_truth,
    track_clip,
)
from eh_core.tracking.roots import (
    GroundContactConfig,
    GroundContactRootEstimator,
    MonocularDepthRootEstimator,
    OnnxDepthModel,
    OnnxDepthSettings,
)
from eh_models.model_product import EgoFormerModel

EGOFORMER_GROUP = "egoformer"
CHECK_TRACKS = "every_tracker_tracked"
CHECK_ALL_CLIPS = "every_tracker_on_every_test_clip"
_T = EgoTrackingConfig()
_G = GroundContactConfig()
_R = GroundTruthRule()


class EgoTracksConfig(dg.Config):
    trackers: list[str] = Field(
        ["sort", "bytetrack", "ground_contact", "egoformer"],
        description="Trackers to run (paper Table 1 rows): sort, bytetrack, simple_baseline (ByteTrack + the mean "
                    "monocular depth in the box, the paper's; needs depth_onnx), ground_contact (ByteTrack + our "
                    "weight-free ground-contact roots), egoformer (ByteTrack + EgoFormer BEV roots).")
    settings: list[str] = Field(list(SETTINGS), description="Table-1 settings to run: 'none' (no tracker sees the camera "
                                                           "poses, the paper's) and/or 'ego_motion' (camera-motion "
                                                           "compensation for every tracker, 2D ones included).")
    depth_onnx: str = Field("", description="SimpleBaseline: a local ONNX monocular depth model (e.g. a MiDaS export; none "
                                            "ships with the project). Required when trackers lists simple_baseline.")
    depth_input_width: int = Field(384, description="SimpleBaseline: the depth network's input width.")
    depth_input_height: int = Field(384, description="SimpleBaseline: the depth network's input height.")
    depth_output: str = Field("inverse_depth", description="SimpleBaseline: 'depth' (metric) or 'inverse_depth' (MiDaS-style) output.")
    depth_scale: float = Field(1.0, description="SimpleBaseline: metres per output unit, or the numerator of scale / output.")
    w3d: float = Field(_T.w3d, description="Weight of the 3D root distance in the 3D-aided runs (w2d = 1; chosen on a synthetic train clip, benchmarks/tracking.py).")
    distance_scale_m: float = Field(_T.distance_scale_m, description="3D distance (m) at which the 3D cost reaches 1 (chosen with w3d on a train clip, benchmarks/tracking.py).")
    gate_max_distance_m: float = Field(_T.gate_max_distance_m, description="3D gate, metres (ByteTrackConfig default).")
    motion: str = Field("kalman", description="Box motion model of every tracker: 'kalman' (SORT's KF-2D, as published) or "
                                              "'static' (no motion model; the ablation of benchmarks/tracking.py, where head turns make the KF-2D lag).")
    reanchor_on_root: bool = Field(_T.bytetrack.reanchor_on_root, description="3D-aided runs: re-anchor each track's predicted box at its KF-3D root projected into the current camera (follows the wearer's head turns).")
    rotation_compensation: bool = Field(_T.bytetrack.rotation_compensation, description="3D-aided runs: warp predicted boxes of tracks without a usable root by the camera's rotation between frames (from camera_poses).")
    root_height_m: float = Field(_G.root_height_m, description="SimpleBaseline pelvis height above the ground (0.53 x 1.70 m stature).")
    egoformer_device: str = Field("auto", description="Torch device of the EgoFormer estimator (auto: GPU when present).")
    min_visible_fraction: float = Field(_R.min_visible_fraction, description="gt_* figures: ground-truth boxes seen less are ignored (simulated detector's 50 % point).")


def _tracking_config(config: EgoTracksConfig, setting: str) -> EgoTrackingConfig:
    base = EgoTrackingConfig()
    if setting not in SETTINGS:
        raise ValueError(f"egoformer_tracks: unknown setting {setting!r}; use {list(SETTINGS)}")
    return EgoTrackingConfig(
        ego_motion=setting == "ego_motion",
        sort=dataclasses.replace(base.sort, motion=config.motion),
        bytetrack=dataclasses.replace(base.bytetrack, motion=config.motion, reanchor_on_root=config.reanchor_on_root,
                                      rotation_compensation=config.rotation_compensation),
        w3d=config.w3d, distance_scale_m=config.distance_scale_m, gate_max_distance_m=config.gate_max_distance_m,
    )


@dg.asset(
    partitions_def=clips_partitions, group_name=EGOFORMER_GROUP, owners=OWNERS, io_manager_key=PRODUCT_IO_MANAGER_KEY,
    code_version="4",  # 4: both Table-1 settings, ground_contact renamed, SimpleBaseline = depth (issue 22)
    kinds={"python", "parquet", "pytorch"},
    pool=GPU_POOL,  # EgoFormer inference runs on the GPU when there is one (egoformer_device "auto")
    check_specs=[dg.AssetCheckSpec(CHECK_TRACKS, asset="egoformer_tracks",
                                   description="Each tracker produced tracks on this test clip.")],
)
@timed  # start / end lines, stage progress (eh_assets.progress)
def egoformer_tracks(context: dg.AssetExecutionContext, config: EgoTracksConfig, clip_manifest: ClipManifest,
                     camera_poses: CameraPoses, egoformer_model: EgoFormerModel):
    """Every tracker on the ego RGB detections (estimates/detections.parquet) of every wearer of a
    test clip; 3D-aided trackers map their roots to the world through camera_poses. Train clips
    give an empty product (they trained the model)."""
    root = Path(clip_manifest.root)
    if clip_manifest.split == "train":
        yield dg.Output(empty_ego_tracks(clip_manifest.clip, root, skipped="train clip"),
                        metadata={"skipped": "train clip"})
        yield not_measured(CHECK_TRACKS, "train clip", skipped="train clip")
        return
    estimators = {}
    if "simple_baseline" in config.trackers:
        if not config.depth_onnx:
            raise ValueError("egoformer_tracks: tracker 'simple_baseline' (the paper's: mean monocular depth in the box) "
                             "needs a depth model: set depth_onnx to a local ONNX file (none ships with the project), "
                             "or run 'ground_contact' instead")
        depth = OnnxDepthModel(config.depth_onnx, (config.depth_input_width, config.depth_input_height),
                               OnnxDepthSettings(output=config.depth_output, scale=config.depth_scale))
        estimators["simple_baseline"] = MonocularDepthRootEstimator(depth)
    if "ground_contact" in config.trackers:
        estimators["ground_contact"] = GroundContactRootEstimator(GroundContactConfig(root_height_m=config.root_height_m))
    if "egoformer" in config.trackers:
        estimators["egoformer"] = egoformer_model.root_estimator(device=config.egoformer_device)
    detections = read_detections(root)
    parts = [track_clip(root, clip_manifest, camera_poses, detections, config.trackers, estimators,
                        _tracking_config(config, setting)) for setting in config.settings]
    tracks = combine_ego_tracks(parts)
    labels = tracks.trackers
    rows_per_tracker = {t: int((tracks.tracker == t).sum()) for t in labels}
    metadata: dict[str, object] = {"devices": len(clip_manifest.ego_devices)}
    metadata.update({f"{t}_rows": n for t, n in rows_per_tracker.items()})
    metadata.update({f"{t}_ids": len({(d, i) for d, i in zip(tracks.device[tracks.tracker == t],
                                                             tracks.track_id[tracks.tracker == t])})
                     for t in labels})
    if clip_manifest.has_gt:
        rule = GroundTruthRule(min_visible_fraction=config.min_visible_fraction)
        for row in evaluate_ego_tracks(tracks, root, rule):
            for key in ("IDF1", "MOTA", "HOTA", "IDs", "FP", "FN"):
                metadata[f"gt_{row['label'].replace('+', '_')}_{key}"] = float(row[key])
    yield dg.Output(tracks, metadata=metadata)
    empty = [t for t, n in rows_per_tracker.items() if n == 0]
    yield bar_check(CHECK_TRACKS, Bar("trackers_without_tracks", len(empty), "<=", 0),
                    severity=dg.AssetCheckSeverity.WARN,
                    metadata={"empty_trackers": ", ".join(empty) or "-", **rows_per_tracker})


class TrackingBenchmarkConfig(dg.Config):
    min_visible_fraction: float = Field(_R.min_visible_fraction, description="Ground-truth boxes seen less are ignored, for every tracker alike (simulated detector's 50 % point).")


@dg.asset(
    group_name=EGOFORMER_GROUP, owners=OWNERS, io_manager_key=PRODUCT_IO_MANAGER_KEY,
    code_version="2",  # 2: one row per tracker and setting (issue 22)
    kinds={"python", "parquet"},
    ins={"egoformer_tracks": dg.AssetIn(partition_mapping=dg.AllPartitionMapping())},
    check_specs=[dg.AssetCheckSpec(CHECK_ALL_CLIPS, asset="tracking_benchmark",
                                   description="Each tracker produced tracks on every test clip.")],
)
@timed  # start / end lines, stage progress (eh_assets.progress)
def tracking_benchmark(context: dg.AssetExecutionContext, config: TrackingBenchmarkConfig,
                       egoformer_tracks: dict[str, EgoTracks]):
    """The paper's Table 1 over every test clip with ground truth: IDF1, MOTA, MOTP, FP, FN, IDs, Rcll, Prcn, plus
    HOTA, one row per tracker and setting (summed over devices and clips), tracker frames/s and root
    estimator instances/s."""
    tested = {clip: t for clip, t in sorted(egoformer_tracks.items()) if not t.skipped}
    scored = {clip: t for clip, t in tested.items() if has_ego_ground_truth(t)}
    rule = GroundTruthRule(min_visible_fraction=config.min_visible_fraction)
    rows = evaluate_ego_tracks(list(scored.values()), rule=rule) if scored else []
    benchmark = TrackingBenchmark.from_rows(rows, clips=list(scored), rule=rule)
    metadata: dict[str, object] = {
        "clips": len(scored), "test_clips_without_gt": ", ".join(sorted(set(tested) - set(scored))) or "-",
        "table": dg.MetadataValue.md(benchmark_markdown(benchmark)),
    }
    for row in rows:
        for key in ("IDF1", "MOTA", "HOTA", "IDs", "tracker_fps"):
            metadata[f"{row['label'].replace('+', '_')}_{key}"] = float(row[key])
    yield dg.Output(benchmark, metadata=metadata)
    trackers = sorted({name for t in tested.values() for name in t.trackers})
    missing = [f"{DISPLAY_NAMES.get(name, name)} on {clip}" for clip, t in tested.items() for name in trackers
               if not (t.tracker == name).any()]
    yield bar_check(CHECK_ALL_CLIPS, Bar("test_clips", len(tested), ">=", 1),
                    Bar("trackers_missing", len(missing), "<=", 0), severity=dg.AssetCheckSeverity.WARN,
                    metadata={"missing": "; ".join(missing) or "-"})
