"""Ego-view tracking and its Table-1 evaluation on a sample clip: ground truth scored against
itself, identity swaps, the ground-truth rule, the trackers on ground-truth boxes, the products."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import read_manifest
from eh_core.capture.estimates import Detections
from eh_core.capture.groundtruth import read_ground_truth
from eh_core.tracking.ego import (
    EgoTrackingConfig,
    EgoTracks,
    GroundTruthRule,
    TrackingBenchmark,
    benchmark_markdown,
    combine_ego_tracks,
    evaluate_ego_tracks,
    track_clip,
    track_ego_view,
)
from eh_core.tracking.roots import GroundContactRootEstimator, ego_frames

CLIP = Path(__file__).resolve().parents[2] / "data_samples" / "fencing_s02"


@pytest.fixture(scope="module")
def clip():
    manifest = read_manifest(CLIP)
    return manifest, camera_poses_from_ground_truth(CLIP), read_ground_truth(CLIP)


def _gt_as_tracks(gt, manifest, rule=GroundTruthRule(), swap_after: int | None = None) -> EgoTracks:
    """The scored ground-truth boxes of every RGB view as one tracker's output (id = person id);
    ``swap_after``: from that frame on, the first two persons of aria01 trade ids."""
    b = gt.boxes2d
    keep = (np.char.endswith(b.view.astype(str), "/rgb") & np.isfinite(b.box_visible).all(1)
            & (b.visible_fraction >= rule.min_visible_fraction))
    device = np.array([v.split("/")[0] for v in b.view[keep]])
    ids = b.person_id[keep].astype(np.int64) + 1
    if swap_after is not None:
        first_two = np.unique(ids[device == "aria01"])[:2]
        late = (device == "aria01") & (b.frame[keep] >= swap_after)
        a, c = first_two
        ids = np.where(late & (ids == a), c, np.where(late & (ids == c), a, ids))
    n = int(keep.sum())
    runs = {f"oracle/{d}": {"frames": list(manifest.frames), "detections": 0, "tracker_seconds": 1.0,
                            "estimator_seconds": 0.0, "roots_estimated": 0, "roots_valid": 0}
            for d in manifest.ego_devices}
    return EgoTracks(tracker=np.full(n, "oracle"), device=device, frame=b.frame[keep].astype(np.int64),
                     track_id=ids, box=b.box_visible[keep], score=np.ones(n, np.float32),
                     root_world=np.full((n, 3), np.nan), clip=manifest.clip, capture_dir=str(CLIP), runs=runs,
                     skipped="")


def test_ground_truth_scored_against_itself_is_perfect_and_an_id_swap_is_counted(clip):
    manifest, _, gt = clip
    (row,) = evaluate_ego_tracks(_gt_as_tracks(gt, manifest))
    # identical boxes and ids: every metric at its best value (exact counts; ratios to fp rounding)
    assert row["IDF1"] == pytest.approx(1.0) and row["MOTA"] == pytest.approx(1.0)
    assert row["HOTA"] == pytest.approx(1.0) and row["MOTP"] == pytest.approx(1.0)
    assert (row["FP"], row["FN"], row["IDs"]) == (0, 0, 0)
    assert row["frames"] == 3 * len(manifest.frames) and row["tracker_fps"] == pytest.approx(len(manifest.frames))
    (swapped,) = evaluate_ego_tracks(_gt_as_tracks(gt, manifest, swap_after=30))
    assert swapped["IDs"] >= 2  # both persons change id once
    assert swapped["IDF1"] < row["IDF1"] - 0.02 and swapped["AssA"] < row["AssA"] - 0.02
    assert swapped["MOTA"] < 1.0 and (swapped["FP"], swapped["FN"]) == (0, 0)  # detection is untouched


def test_weakly_visible_people_are_ignored_not_counted_against_a_tracker(clip):
    manifest, _, gt = clip
    strict = GroundTruthRule(min_visible_fraction=0.3)
    # a "tracker" that also reports the people the rule ignores (visible fraction < 0.3)
    everyone = _gt_as_tracks(gt, manifest, rule=GroundTruthRule(min_visible_fraction=0.0))
    only_scored = _gt_as_tracks(gt, manifest, rule=strict)
    assert everyone.num_rows > only_scored.num_rows  # the sample clip has such people
    (row,) = evaluate_ego_tracks(everyone, rule=strict)
    assert (row["FP"], row["FN"]) == (0, 0)  # the extra boxes are neither hits nor false positives
    (lenient,) = evaluate_ego_tracks(only_scored, rule=GroundTruthRule(min_visible_fraction=0.0))
    assert lenient["FN"] == everyone.num_rows - only_scored.num_rows  # demanded under a looser rule


def test_trackers_on_ground_truth_boxes_and_the_3d_roots_help(clip):
    manifest, poses, gt = clip
    b = gt.boxes2d
    keep = np.char.endswith(b.view.astype(str), "/rgb") & np.isfinite(b.box_visible).all(1) & (b.visible_fraction >= 0.3)
    det = Detections(view=b.view[keep], frame=b.frame[keep], box=b.box_visible[keep],
                     score=np.full(int(keep.sum()), 0.9, np.float32), source="gt", simulated=True, parameters={})
    tracks = track_clip(CLIP, manifest, poses, det, ["sort", "bytetrack", "ground_contact"],
                        {"ground_contact": GroundContactRootEstimator()}, EgoTrackingConfig(ego_motion=True))
    assert sorted(tracks.runs) == sorted(f"{t}+ego/{d}" for t in ("sort", "bytetrack", "ground_contact")
                                         for d in manifest.ego_devices)
    assert tracks.trackers == ["sort+ego", "bytetrack+ego", "ground_contact+ego"]
    again = EgoTracks.from_table(tracks.to_table())
    np.testing.assert_array_equal(again.box, tracks.box)
    assert again.runs == tracks.runs
    sb = tracks.tracker == "ground_contact+ego"
    assert np.isfinite(tracks.root_world[sb]).all(axis=1).mean() > 0.9  # tracked in 3D
    assert np.isnan(tracks.root_world[~sb]).all()  # 2D trackers have no roots
    run = tracks.runs["ground_contact+ego/aria01"]
    assert run["roots_valid"] > 0.9 * run["roots_estimated"] and run["estimator_seconds"] > 0
    rows = {r["tracker"]: r for r in evaluate_ego_tracks(tracks)}
    assert [r["name"] for r in evaluate_ego_tracks(tracks)] == ["SORT", "ByteTrack", "ground-contact baseline"]
    assert {r["setting"] for r in rows.values()} == {"ego_motion"}
    # Perfect boxes, yet the wearers' fast head turns (docs/synth.md: up to 400 deg/s at 20 fps)
    # move people tens of pixels per frame: measured IDF1 0.50 SORT, 0.61 ByteTrack, 0.93
    # SimpleBaseline, IDs 9 / 8 / 1 (deterministic: no randomness in trackers or data). The bounds
    # keep the ordering the paper reports with a margin of over half the measured gaps.
    assert rows["bytetrack"]["Rcll"] > 0.85 and rows["bytetrack"]["Prcn"] > 0.95
    assert rows["ground_contact"]["IDF1"] > rows["bytetrack"]["IDF1"] + 0.1
    assert rows["ground_contact"]["IDs"] < rows["bytetrack"]["IDs"]

    # The paper's setting: no tracker sees the camera. Same detections, so the rows differ only by the
    # compensation; the 2D trackers' predictions then lag the head turns (SORT/ByteTrack get rotation
    # compensation only with ego_motion).
    plain = track_clip(CLIP, manifest, poses, det, ["sort", "bytetrack", "ground_contact"],
                       {"ground_contact": GroundContactRootEstimator()})
    assert plain.trackers == ["sort", "bytetrack", "ground_contact"]
    both = evaluate_ego_tracks([combine_ego_tracks([plain, tracks])])
    assert [(r["tracker"], r["setting"]) for r in both] == [
        (t, s) for s in ("none", "ego_motion") for t in ("sort", "bytetrack", "ground_contact")]
    by = {(r["tracker"], r["setting"]): r for r in both}
    for t in ("sort", "bytetrack"):
        assert by[(t, "ego_motion")]["IDF1"] != by[(t, "none")]["IDF1"], t  # the 2D trackers got the camera too
    # Measured (deterministic): IDF1 / IDs without -> with compensation: SORT 0.50 / 9 -> 0.86 / 3,
    # ByteTrack 0.61 / 8 -> 0.84 / 4, ground-contact 0.93 / 1 -> 0.96 / 1.
    assert by[("sort", "ego_motion")]["IDF1"] > by[("sort", "none")]["IDF1"] + 0.15

    bench = TrackingBenchmark.from_rows(list(rows.values()), clips=[manifest.clip])
    back = TrackingBenchmark.from_table(bench.to_table())
    for name in ("tracker", "setting", "IDF1", "IDs", "estimator_instances_per_s"):
        np.testing.assert_array_equal(getattr(back, name), getattr(bench, name))  # NaN == NaN here
    assert back.clips == [manifest.clip] and back.gt_rule["min_visible_fraction"] == 0.3
    table = benchmark_markdown(bench)
    assert table.count("\n") == 2 + 2 and "| ground-contact baseline | yes |" in table and "IDF1" in table.splitlines()[0]
    assert f"| {100 * rows['ground_contact']['IDF1']:.1f} |" in table


def test_runs_combine_and_bad_calls_are_refused(clip):
    manifest, poses, _ = clip
    det = Detections(view=np.array(["aria01/rgb"]), frame=np.array([1]), box=np.array([[10, 10, 40, 90]], np.float32),
                     score=np.array([0.9], np.float32), source="x", simulated=True, parameters={})
    frames = ego_frames(CLIP, manifest, poses, "aria01")
    one = track_ego_view(det, frames, "bytetrack", None, manifest.fps, clip=manifest.clip)
    with pytest.raises(ValueError, match="no capture_dir"):
        evaluate_ego_tracks(one)
    one = dataclasses.replace(one, capture_dir=str(CLIP))
    assert one.num_rows == 1 and one.runs["bytetrack/aria01"]["detections"] == 1  # born in frame 1, then lost
    with pytest.raises(ValueError, match="given twice"):
        combine_ego_tracks([one, one])
    with pytest.raises(ValueError, match="unknown ego tracker"):
        track_ego_view(det, frames, "deepsort", None, manifest.fps)
    with pytest.raises(ValueError, match="needs a root_estimator"):
        track_ego_view(det, frames, "bytetrack_3d", None, manifest.fps)
    other = ego_frames(CLIP, manifest, poses, "aria02")
    with pytest.raises(ValueError, match="several devices"):
        track_ego_view(det, frames + other, "sort", None, manifest.fps)
    with pytest.raises(ValueError, match="no root estimator"):
        track_clip(CLIP, manifest, poses, det, ["egoformer"], {})
    (row,) = evaluate_ego_tracks(one)
    b = clip[2].boxes2d
    scored = int(((b.view == "aria01/rgb") & np.isfinite(b.box_visible).all(1) & (b.visible_fraction >= 0.3)).sum())
    hits = scored - row["FN"]
    assert hits in (0, 1) and row["FP"] + hits == 1  # the one reported box is a hit or a false positive
