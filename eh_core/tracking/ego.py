"""Tracking people in a wearer's ego RGB view and scoring it like the paper's Table 1.

* :func:`ego_detections` — one device's RGB detections from ``estimates/detections.parquet``.
* :func:`track_ego_view` — SORT, ByteTrack, or the 3D-aided ByteTrack (a :class:`RootEstimator`'s
  camera-frame roots mapped to the world through each frame's camera for the KF-3D) over them.
  Table-1 rows: ``SimpleBaseline`` = the 3D-aided ByteTrack with the paper's root, the mean
  monocular depth inside the box (:class:`~eh_core.tracking.roots.MonocularDepthRootEstimator`,
  needs a depth model); ``ground-contact baseline`` = the same with our weight-free
  :class:`~eh_core.tracking.roots.GroundContactRootEstimator`; ``EgoFormer`` = the same with the
  EgoFormer estimator; every tracker sees the same detections and the same settings.
* :class:`EgoTracks` — the tracks of several trackers and devices of one clip (one product).
* :func:`evaluate_ego_tracks` — HOTA / CLEAR / Identity (TrackEval's, :mod:`eh_core.metrics`)
  against ``gt/boxes2d.parquet`` of the ``ariaNN/rgb`` views, summed over devices and clips,
  under one rule for which ground-truth boxes count (:class:`GroundTruthRule`).
* :class:`TrackingBenchmark` — the table (one row per tracker) and :func:`benchmark_markdown`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from eh_core.capture.estimates import Detections
from eh_core.capture.groundtruth import GTBoxes2D, read_product_file
from eh_core.metrics.boxes import ltwh_to_xyxy
from eh_core.metrics.mot import MotMetrics, combine, evaluate_mot
from eh_core.products import Product
from eh_core.realdata.mot17 import MotSequence
from eh_core.tracking.bytetrack import ByteTrackConfig, ByteTracker
from eh_core.tracking.kalman import roots_camera_to_world
from eh_core.tracking.roots import EgoFrame, RootEstimator
from eh_core.tracking.sort import SortConfig, SortTracker

EGO_TRACKERS = ("sort", "bytetrack", "bytetrack_3d")

DISPLAY_NAMES = {
    "sort": "SORT",
    "bytetrack": "ByteTrack",
    "simple_baseline": "SimpleBaseline",
    "ground_contact": "ground-contact baseline",
    "egoformer": "EgoFormer",
}
"""Row names of the table, by tracker label (a 3D-aided run is labelled by its estimator)."""

TABLE_ORDER = ("sort", "bytetrack", "simple_baseline", "ground_contact", "egoformer")

NO_EGO_MOTION, EGO_MOTION = "none", "ego_motion"
"""The two settings of Table 1: no camera-motion compensation (the paper's), and it for every tracker."""
SETTINGS = (NO_EGO_MOTION, EGO_MOTION)
EGO_MOTION_SUFFIX = "+ego"
"""Appended to a run's tracker label under ``EgoTrackingConfig(ego_motion=True)``."""


def split_label(label: str) -> tuple[str, str]:
    """A run label -> (tracker, setting): ``"sort+ego"`` -> ``("sort", "ego_motion")``."""
    if label.endswith(EGO_MOTION_SUFFIX):
        return label[: -len(EGO_MOTION_SUFFIX)], EGO_MOTION
    return label, NO_EGO_MOTION


# MOTChallenge classes reused for the evaluation: 1 = a scored person, 8 = "distractor" (a
# person too occluded to count: a tracker box on it is neither a hit nor a false positive).
_SCORED, _IGNORED = 1, 8


@dataclasses.dataclass(frozen=True)
class EgoTrackingConfig:
    """Tracker settings shared by every tracker of the comparison."""

    sort: SortConfig = dataclasses.field(default_factory=SortConfig)
    """SORT: abewley/sort defaults."""
    bytetrack: ByteTrackConfig = dataclasses.field(default_factory=lambda: ByteTrackConfig(max_aspect_ratio=None))
    """ByteTrack (2D) and the base of the 3D-aided runs: ifzhang/ByteTrack defaults except
    ``max_aspect_ratio=None``: ByteTrack drops boxes wider than 1.6 x their height as "not a
    standing pedestrian", but Aria RGB images in sensor orientation show people lying sideways."""
    w3d: float = 2.0
    """Weight of the 3D root distance in the 3D-aided runs (``w2d`` stays 1; the cost is
    ``w2d (1 - IoU) + w3d (distance, normalized)``). Chosen with ``distance_scale_m`` on a
    synthetic *train* clip (``benchmarks/tracking.py``'s 3 x 3 grid, w3d 0.5-2, scale 1-3 m,
    best SimpleBaseline IDF1): under head turns IoU says little, the world root a lot."""
    distance_scale_m: float = 3.0
    """3D distance at which the normalised 3D cost reaches 1 (chosen with ``w3d``). With the 2 m
    gate the 3D cost never saturates inside the gate, so nearer roots always cost less."""
    gate_max_distance_m: float = 2.0
    """3D gate: roots farther apart cannot match (ByteTrackConfig's default)."""
    ego_motion: bool = False
    """Camera-motion compensation for *every* tracker or for none. False (the paper's setting): no
    tracker sees the camera poses, every box prediction is the KF-2D's. True: every tracker gets
    each frame's camera; SORT and ByteTrack move their predicted boxes by the camera's rotation
    (``rotation_compensation``), the 3D-aided runs also re-anchor on their roots
    (``reanchor_on_root``). Runs are labelled ``<tracker>+ego`` (:data:`EGO_MOTION_SUFFIX`)."""

    @property
    def setting(self) -> str:
        """``"ego_motion"`` or ``"none"``: the Table-1 setting this config tracks under."""
        return EGO_MOTION if self.ego_motion else NO_EGO_MOTION

    def bytetrack_3d(self) -> ByteTrackConfig:
        return dataclasses.replace(self.bytetrack, w3d=self.w3d, distance_scale_m=self.distance_scale_m,
                                   gate_max_distance_m=self.gate_max_distance_m)


# =========================================================================== tracks
@dataclasses.dataclass(frozen=True)
class EgoTracks(Product):
    """Tracks in ego RGB views: several trackers x devices of one clip (N rows).

    Columns:
        tracker     (N,) str     tracker label: ``sort``, ``bytetrack`` or the root estimator's
                                 name for a 3D-aided run (``simple_baseline``, ``egoformer``, ...)
        device      (N,) str     ``aria01``
        frame       (N,) int64   frame index (``%05d`` of the images)
        track_id    (N,) int64   positive, unique per (tracker, device)
        box         (N, 4) f4    ``[x0, y0, x1, y1]`` RGB pixels (the track's box after the update)
        score       (N,) f4      score of the track's last matched detection
        root_world  (N, 3) f8    the track's KF-3D root (world, metres); NaN for 2D trackers
    Attributes:
        clip         partition key
        capture_dir  absolute path of the capture (for the evaluation against its ``gt/``)
        runs         ``"tracker/device"`` -> {"frames": [ints], "detections", "tracker_seconds",
                     "estimator_seconds", "roots_estimated", "roots_valid"}: what each run saw and
                     its CPU time (``time.process_time``)
        skipped      why nothing was tracked (``"train clip"``), else ``""``
    """

    SCHEMA_VERSION = 1

    tracker: np.ndarray
    device: np.ndarray
    frame: np.ndarray
    track_id: np.ndarray
    box: np.ndarray
    score: np.ndarray
    root_world: np.ndarray
    clip: str
    capture_dir: str
    runs: dict
    skipped: str

    @property
    def trackers(self) -> list[str]:
        """Tracker labels that ran, in first-run order."""
        return list(dict.fromkeys(key.split("/")[0] for key in self.runs))

    def select(self, tracker: str, device: str) -> EgoTracks:
        """The rows of one run (attributes keep only that run)."""
        keep = (self.tracker == tracker) & (self.device == device)
        key = f"{tracker}/{device}"
        return dataclasses.replace(
            self, **{f: getattr(self, f)[keep] for f in _EGO_COLUMNS},
            runs={key: self.runs[key]} if key in self.runs else {},
        )


_EGO_COLUMNS = ("tracker", "device", "frame", "track_id", "box", "score", "root_world")


def empty_ego_tracks(clip: str, capture_dir: str | Path, skipped: str = "") -> EgoTracks:
    """An EgoTracks without rows or runs (e.g. for a train clip: ``skipped="train clip"``)."""
    return EgoTracks(
        tracker=np.zeros(0, dtype=str), device=np.zeros(0, dtype=str), frame=np.zeros(0, np.int64),
        track_id=np.zeros(0, np.int64), box=np.zeros((0, 4), np.float32), score=np.zeros(0, np.float32),
        root_world=np.zeros((0, 3)), clip=clip, capture_dir=str(capture_dir), runs={}, skipped=skipped,
    )


def combine_ego_tracks(parts: Sequence[EgoTracks]) -> EgoTracks:
    """One EgoTracks from runs of the same clip (distinct tracker/device keys)."""
    if not parts:
        raise ValueError("combine_ego_tracks: nothing to combine")
    clips = {p.clip for p in parts}
    if len(clips) > 1:
        raise ValueError(f"combine_ego_tracks: runs of several clips {sorted(clips)}")
    runs: dict = {}
    for p in parts:
        twice = set(runs) & set(p.runs)
        if twice:
            raise ValueError(f"combine_ego_tracks: run {sorted(twice)[0]!r} given twice")
        runs.update(p.runs)
    return dataclasses.replace(
        parts[0], **{f: np.concatenate([getattr(p, f) for p in parts]) for f in _EGO_COLUMNS}, runs=runs,
        skipped="" if runs else parts[0].skipped,
    )


def ego_detections(detections: Detections, device: str) -> Detections:
    """The rows of ``detections`` in ``device``'s RGB view (``f"{device}/rgb"``)."""
    keep = np.asarray(detections.view) == f"{device}/rgb"
    return dataclasses.replace(detections, view=detections.view[keep], frame=detections.frame[keep],
                               box=detections.box[keep], score=detections.score[keep])


def xyxy_to_ltwh(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) ``[x0, y0, x1, y1]`` -> (N, 4) ``[left, top, width, height]``."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.concatenate([b[:, :2], b[:, 2:] - b[:, :2]], axis=1)


def track_ego_view(
    detections: Detections,
    frames: list[EgoFrame],
    tracker: str,
    root_estimator: RootEstimator | None,
    fps: float,
    config: EgoTrackingConfig | None = None,
    *,
    clip: str = "",
    capture_dir: str | Path = "",
) -> EgoTracks:
    """Track the people in one device's RGB view.

    ``detections``: any Detections (only ``f"{device}/rgb"`` rows are used; the device is that of
    ``frames``). ``frames``: the device's frames with a camera pose (:func:`ego_frames`), in time
    order; every frame is fed to the tracker, frames without detections too. ``tracker``:
    ``"sort"`` | ``"bytetrack"`` | ``"bytetrack_3d"`` (needs ``root_estimator``; its roots are
    mapped through the frame's camera to the world). ``fps``: frame rate (ByteTrack's buffer and
    the KF-3D time step). The run is labelled by the tracker, or by the estimator's name for
    ``bytetrack_3d``. Tracker and estimator CPU seconds are recorded separately in ``runs``.
    With ``config.ego_motion`` every tracker gets each frame's camera, so its predicted boxes follow
    the wearer's head (rotation for all; ``bytetrack_3d`` also re-anchors on its roots,
    ``config.bytetrack.reanchor_on_root`` / ``rotation_compensation``, :mod:`ego_motion`), and the
    run's label gets :data:`EGO_MOTION_SUFFIX`; without it no tracker sees the camera.
    """
    config = config or EgoTrackingConfig()
    if tracker not in EGO_TRACKERS:
        raise ValueError(f"unknown ego tracker {tracker!r}; choose one of {', '.join(EGO_TRACKERS)}")
    if tracker == "bytetrack_3d" and root_estimator is None:
        raise ValueError("tracker 'bytetrack_3d' needs a root_estimator")
    if not frames:
        raise ValueError("track_ego_view: no frames (does the device have camera poses?)")
    devices = {f.device for f in frames}
    if len(devices) != 1:
        raise ValueError(f"track_ego_view: frames of several devices {sorted(devices)}")
    device = frames[0].device
    label = (root_estimator.name if tracker == "bytetrack_3d" else tracker) + (EGO_MOTION_SUFFIX if config.ego_motion else "")
    det = ego_detections(detections, device)
    if tracker == "sort":
        engine: SortTracker | ByteTracker = SortTracker(config.sort)
    else:
        engine = ByteTracker(config.bytetrack_3d() if tracker == "bytetrack_3d" else config.bytetrack, frame_rate=fps)

    order = np.argsort(det.frame, kind="stable")
    frame_sorted = np.asarray(det.frame)[order]
    out_frame, out_id, out_box, out_score, out_root = [], [], [], [], []
    tracker_s = estimator_s = 0.0
    estimated = valid = 0
    for ego in frames:
        lo, hi = np.searchsorted(frame_sorted, [ego.frame, ego.frame + 1])
        rows = order[lo:hi]
        boxes_xyxy = np.asarray(det.box[rows], dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(det.score[rows], dtype=np.float64)
        roots_world = None
        if tracker == "bytetrack_3d":
            start = time.process_time()
            roots_cam = np.asarray(root_estimator.estimate(ego, boxes_xyxy), dtype=np.float64).reshape(-1, 3)
            estimator_s += time.process_time() - start
            if len(roots_cam) != len(boxes_xyxy):
                raise ValueError(f"{root_estimator.name}: {len(roots_cam)} roots for {len(boxes_xyxy)} boxes")
            roots_world = roots_camera_to_world(roots_cam, ego.camera.T_world_cam)
            estimated += len(roots_cam)
            valid += int(np.isfinite(roots_cam).all(axis=1).sum())
        start = time.process_time()
        camera = ego.camera if config.ego_motion else None  # every tracker or none (the paper's setting)
        if tracker == "sort":
            result = engine.update(xyxy_to_ltwh(boxes_xyxy), scores, camera=camera)
        else:
            result = engine.update(xyxy_to_ltwh(boxes_xyxy), scores, roots_world, camera=camera)
        tracker_s += time.process_time() - start
        out_frame.append(np.full(len(result.track_ids), ego.frame, dtype=np.int64))
        out_id.append(result.track_ids)
        out_box.append(ltwh_to_xyxy(result.boxes_ltwh))
        out_score.append(result.scores)
        out_root.append(result.roots_world)
    n = int(sum(len(f) for f in out_frame))
    return EgoTracks(
        tracker=np.full(n, label, dtype=object).astype(str), device=np.full(n, device, dtype=object).astype(str),
        frame=np.concatenate(out_frame), track_id=np.concatenate(out_id).astype(np.int64),
        box=np.concatenate(out_box).astype(np.float32).reshape(-1, 4),
        score=np.concatenate(out_score).astype(np.float32),
        root_world=np.concatenate(out_root).reshape(-1, 3).astype(np.float64),
        clip=clip, capture_dir=str(capture_dir),
        runs={f"{label}/{device}": {
            "frames": [f.frame for f in frames], "detections": int(len(det.frame)),
            "tracker_seconds": tracker_s, "estimator_seconds": estimator_s,
            "roots_estimated": estimated, "roots_valid": valid,
        }},
        skipped="",
    )


# =========================================================================== evaluation
@dataclasses.dataclass(frozen=True)
class GroundTruthRule:
    """Which ground-truth person boxes of an ego RGB view count, the same for every tracker.

    A box counts when its visible silhouette exists (``box_visible`` finite) and at least
    ``min_visible_fraction`` of the person's camera-facing surface is seen. A person below the
    threshold but with visible pixels is *ignored* (as MOTChallenge treats distractors): a track
    on them is neither a hit nor a false positive. The wearer never appears in their own views
    (docs/capture-format.md). The default 0.3 is the simulated detector's 50 % point
    (``visible_fraction_mid`` in docs/synth.md): people it cannot see reliably are not demanded.
    """

    min_visible_fraction: float = 0.3
    min_visible_pixels: int = 1
    """Rows with fewer rendered pixels are dropped entirely (nothing to find)."""


def ego_ground_truth(gt_boxes: GTBoxes2D, device: str, frames: Sequence[int], rule: GroundTruthRule) -> MotSequence:
    """The device's RGB ground truth at ``frames`` as a MOT ground truth (frames renumbered
    ``1..len(frames)``; class 1 scored, class 8 ignored, per ``rule``)."""
    index = {int(f): i + 1 for i, f in enumerate(frames)}
    view = np.asarray(gt_boxes.view) == f"{device}/rgb"
    frame_ok = np.array([int(f) in index for f in gt_boxes.frame], dtype=bool)
    box = np.asarray(gt_boxes.box_visible, dtype=np.float64)
    seen = np.isfinite(box).all(axis=1) & (np.asarray(gt_boxes.visible_pixels) >= rule.min_visible_pixels)
    rows = np.flatnonzero(view & frame_ok & seen)
    scored = np.asarray(gt_boxes.visible_fraction)[rows] >= rule.min_visible_fraction
    return MotSequence(
        frames=np.array([index[int(f)] for f in gt_boxes.frame[rows]], dtype=np.int64),
        ids=np.asarray(gt_boxes.person_id)[rows].astype(np.int64),
        boxes_ltwh=xyxy_to_ltwh(box[rows]),
        conf=np.ones(len(rows)),
        classes=np.where(scored, _SCORED, _IGNORED).astype(np.int64),
        visibility=np.asarray(gt_boxes.visible_fraction, dtype=np.float64)[rows],
    )


def run_as_mot(tracks: EgoTracks, tracker: str, device: str, frames: Sequence[int]) -> MotSequence:
    """One run's tracks as a MOT result sequence (frames renumbered like :func:`ego_ground_truth`)."""
    index = {int(f): i + 1 for i, f in enumerate(frames)}
    keep = np.flatnonzero((tracks.tracker == tracker) & (tracks.device == device))
    n = len(keep)
    return MotSequence(
        frames=np.array([index[int(f)] for f in tracks.frame[keep]], dtype=np.int64),
        ids=tracks.track_id[keep].astype(np.int64), boxes_ltwh=xyxy_to_ltwh(tracks.box[keep]),
        conf=tracks.score[keep].astype(np.float64), classes=np.full(n, -1, np.int64), visibility=np.full(n, np.nan),
    )


def ego_metrics(tracks: EgoTracks, capture_dir: str | Path | None = None,
                rule: GroundTruthRule | None = None) -> dict[str, list[MotMetrics]]:
    """tracker label -> the metrics of each of its device runs in this clip. ``capture_dir``
    (default ``tracks.capture_dir``) holds ``gt/boxes2d.parquet``."""
    rule = rule or GroundTruthRule()
    if not tracks.runs:
        return {}
    if capture_dir is None and not tracks.capture_dir:
        raise ValueError(f"EgoTracks of clip {tracks.clip!r} carry no capture_dir: pass the capture folder")
    folder = Path(capture_dir if capture_dir is not None else tracks.capture_dir)
    gt_boxes = read_product_file(folder / "gt" / "boxes2d.parquet", GTBoxes2D)
    out: dict[str, list[MotMetrics]] = {}
    for key, run in tracks.runs.items():
        tracker, device = key.split("/")
        frames = run["frames"]
        gt = ego_ground_truth(gt_boxes, device, frames, rule)
        pred = run_as_mot(tracks, tracker, device, frames)
        out.setdefault(tracker, []).append(evaluate_mot(gt, pred, num_frames=len(frames)))
    return out


def has_ego_ground_truth(tracks: EgoTracks) -> bool:
    """Whether the clip of ``tracks`` has the ground truth the evaluation reads (gt/boxes2d.parquet)."""
    return bool(tracks.capture_dir) and (Path(tracks.capture_dir) / "gt" / "boxes2d.parquet").is_file()


METRIC_COLUMNS = ("IDF1", "MOTA", "MOTP", "FP", "FN", "IDs", "Rcll", "Prcn", "HOTA", "DetA", "AssA")
"""Table 1 of the paper (IDF1, MOTA, MOTP, FP, FN, IDs, Rcll, Prcn) plus HOTA, DetA, AssA."""


def evaluate_ego_tracks(tracks: EgoTracks | Iterable[EgoTracks], capture_dir: str | Path | None = None,
                        rule: GroundTruthRule | None = None) -> list[dict]:
    """One row per run label (tracker and setting): Table-1 metrics summed over the devices of each
    clip and over the clips (TrackEval's COMBINED), plus speed.

    ``tracks``: one clip's EgoTracks, or several (each evaluated against its own
    ``capture_dir`` attribute; ``capture_dir`` overrides it for a single clip). Row keys:
    ``tracker``, ``name`` (display name), :data:`METRIC_COLUMNS` (ratios as fractions;
    ``IDs`` = identity switches), ``frames`` (frames tracked, all runs), ``tracker_fps`` (frames
    per CPU second of the tracker alone), ``estimator_instances_per_s`` (root estimates per CPU
    second; NaN for 2D trackers), ``label`` (the run label, e.g. ``sort+ego``), ``setting``
    (``"none"`` | ``"ego_motion"``, :data:`SETTINGS`); ``tracker`` is the label without the setting.
    Rows are ordered by setting, then :data:`TABLE_ORDER`.
    """
    items = [tracks] if isinstance(tracks, EgoTracks) else list(tracks)
    if capture_dir is not None and len(items) != 1:
        raise ValueError("evaluate_ego_tracks: capture_dir overrides one clip's folder; several clips given")
    per_tracker: dict[str, list[MotMetrics]] = {}
    speed: dict[str, list[float]] = {}
    for item in items:
        for tracker, metrics in ego_metrics(item, capture_dir, rule).items():
            per_tracker.setdefault(tracker, []).extend(metrics)
        for key, run in item.runs.items():
            s = speed.setdefault(key.split("/")[0], [0.0, 0.0, 0.0, 0.0])
            s[0] += len(run["frames"])
            s[1] += run["tracker_seconds"]
            s[2] += run["roots_estimated"]
            s[3] += run["estimator_seconds"]
    def rank(label: str) -> tuple:
        tracker, setting = split_label(label)
        return SETTINGS.index(setting), TABLE_ORDER.index(tracker) if tracker in TABLE_ORDER else len(TABLE_ORDER), tracker

    rows = []
    for label in sorted(per_tracker, key=rank):
        summary = combine(per_tracker[label]).summary()
        frames, tracker_s, instances, estimator_s = speed[label]
        tracker, setting = split_label(label)
        rows.append({
            "label": label, "tracker": tracker, "setting": setting, "name": DISPLAY_NAMES.get(tracker, tracker),
            "IDF1": summary["IDF1"], "MOTA": summary["MOTA"], "MOTP": summary["MOTP"],
            "FP": int(summary["FP"]), "FN": int(summary["FN"]), "IDs": int(summary["IDSW"]),
            "Rcll": summary["CLR_Re"], "Prcn": summary["CLR_Pr"],
            "HOTA": summary["HOTA"], "DetA": summary["DetA"], "AssA": summary["AssA"],
            "frames": int(frames),
            "tracker_fps": frames / tracker_s if tracker_s > 0 else float("nan"),
            "estimator_instances_per_s": instances / estimator_s if estimator_s > 0 else float("nan"),
        })
    return rows


# =========================================================================== the table
@dataclasses.dataclass(frozen=True)
class TrackingBenchmark(Product):
    """The Table-1 comparison, one row per tracker and setting (R rows).

    Columns: ``tracker``, ``setting`` (``"none"``: no camera-motion compensation, the paper's;
    ``"ego_motion"``: it for every tracker), ``name`` (R,) str; ``IDF1 MOTA MOTP Rcll Prcn HOTA DetA AssA`` (R,) f8
    fractions; ``FP FN IDs frames`` (R,) int64; ``tracker_fps`` (R,) f8 frames per CPU second of
    the tracker alone; ``estimator_instances_per_s`` (R,) f8 root estimates per CPU second (NaN
    for 2D trackers).
    Attributes: ``clips`` the clips evaluated; ``gt_rule`` the :class:`GroundTruthRule`.
    """

    SCHEMA_VERSION = 2  # 2: the setting column (issue 22)

    tracker: np.ndarray
    setting: np.ndarray
    name: np.ndarray
    IDF1: np.ndarray
    MOTA: np.ndarray
    MOTP: np.ndarray
    FP: np.ndarray
    FN: np.ndarray
    IDs: np.ndarray
    Rcll: np.ndarray
    Prcn: np.ndarray
    HOTA: np.ndarray
    DetA: np.ndarray
    AssA: np.ndarray
    frames: np.ndarray
    tracker_fps: np.ndarray
    estimator_instances_per_s: np.ndarray
    clips: list
    gt_rule: dict

    @classmethod
    def from_rows(cls, rows: Sequence[dict], clips: Sequence[str], rule: GroundTruthRule | None = None) -> TrackingBenchmark:
        ints = {"FP", "FN", "IDs", "frames"}
        columns = {}
        for f in dataclasses.fields(cls):
            if f.name in ("clips", "gt_rule"):
                continue
            values = [r[f.name] for r in rows]
            if f.name in ("tracker", "setting", "name"):
                columns[f.name] = np.array(values, dtype=object).astype(str) if values else np.zeros(0, dtype=str)
            else:
                columns[f.name] = np.array(values, dtype=np.int64 if f.name in ints else np.float64)
        return cls(**columns, clips=list(clips), gt_rule=dataclasses.asdict(rule or GroundTruthRule()))

    def rows(self) -> list[dict]:
        names = [f.name for f in dataclasses.fields(self) if f.name not in ("clips", "gt_rule")]
        return [{n: getattr(self, n)[i].item() for n in names} for i in range(self.num_rows)]


def benchmark_markdown(benchmark: TrackingBenchmark) -> str:
    """The table as Markdown: tracker, setting (ego-motion compensation yes / no), Table 1's columns (percentages, counts), HOTA, tracker frames/s and
    estimator instances/s."""
    head = ("| tracker | ego-motion comp. | IDF1 | MOTA | MOTP | FP | FN | IDs | Rcll | Prcn | HOTA | DetA | AssA "
            "| tracker fps | estimator inst/s |")
    lines = [head, "| --- | --- " + "| ---: " * 13 + "|"]
    for r in benchmark.rows():
        def pct(key: str) -> str:
            return f"{100 * r[key]:.1f}"
        est = r["estimator_instances_per_s"]
        lines.append(
            f"| {r['name']} | {'yes' if r['setting'] == EGO_MOTION else 'no'} | {pct('IDF1')} | {pct('MOTA')} | {pct('MOTP')} | {r['FP']} | {r['FN']} | {r['IDs']} "
            f"| {pct('Rcll')} | {pct('Prcn')} | {pct('HOTA')} | {pct('DetA')} | {pct('AssA')} "
            f"| {r['tracker_fps']:.0f} | {'-' if not np.isfinite(est) else f'{est:.0f}'} |"
        )
    return "\n".join(lines)


def track_clip(
    capture_dir: str | Path,
    manifest,
    camera_poses,
    detections: Detections,
    trackers: Sequence[str],
    estimators: dict[str, RootEstimator] | None = None,
    config: EgoTrackingConfig | None = None,
) -> EgoTracks:
    """Every tracker of ``trackers`` on every ego device of a clip, one EgoTracks.

    A name is ``"sort"``, ``"bytetrack"``, or the label of a 3D-aided ByteTrack run whose
    estimator is ``estimators[name]`` (e.g. ``"ground_contact"`` ->
    ``GroundContactRootEstimator()``). ``manifest``: the clip's ClipManifest; ``camera_poses``:
    its CameraPoses (RGB poses and ground plane)."""
    from eh_core.tracking.roots import ego_frames

    estimators = estimators or {}
    unknown = [t for t in trackers if t not in ("sort", "bytetrack") and t not in estimators]
    if unknown:
        raise ValueError(f"track_clip: no root estimator for {unknown}; given: {sorted(estimators)}")
    parts = []
    for device in manifest.ego_devices:
        frames = ego_frames(Path(capture_dir), manifest, camera_poses, device)
        for name in trackers:
            if name in ("sort", "bytetrack"):
                parts.append(track_ego_view(detections, frames, name, None, manifest.fps, config,
                                            clip=manifest.clip, capture_dir=capture_dir))
                continue
            estimator = estimators[name]
            if estimator.name != name:
                raise ValueError(f"track_clip: estimator for {name!r} is named {estimator.name!r}")
            parts.append(track_ego_view(detections, frames, "bytetrack_3d", estimator, manifest.fps, config,
                                        clip=manifest.clip, capture_dir=capture_dir))
    if not parts:
        return empty_ego_tracks(manifest.clip, capture_dir, skipped="no ego devices")
    return combine_ego_tracks(parts)
