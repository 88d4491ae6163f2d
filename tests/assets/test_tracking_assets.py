"""egoformer_tracks and tracking_benchmark materialized by Dagster on both sample clips: the test
clip is tracked by every tracker (EgoFormer from a real, untrained tiny checkpoint: the wiring,
not the accuracy, is under test), the train clip is skipped, the table covers the test clip."""

from __future__ import annotations

from pathlib import Path

import dagster as dg
import numpy as np
import pytest
import torch

from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.defs.assets.tracking import egoformer_tracks, tracking_benchmark
from eh_assets.definitions import build_resources
from eh_assets.defs.io_manager import read_product, write_product
from eh_assets.defs.partitions import CLIPS, clips_partitions
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import discover_captures
from eh_core.tracking.ego import EgoTracks, TrackingBenchmark, evaluate_ego_tracks
from eh_models.checkpoint import save_checkpoint
from eh_models.config import tiny_config
from eh_models.egoformer import EgoFormer
from eh_models.model_product import EgoFormerModel

DATA = Path(__file__).resolve().parents[2] / "data_samples"
TRACKERS = ["sort", "bytetrack", "ground_contact", "egoformer"]
LABELS = TRACKERS + [f"{t}+ego" for t in TRACKERS]  # both Table-1 settings: none, ego-motion for every tracker


def _untrained_model(storage: Path) -> EgoFormerModel:
    torch.manual_seed(0)
    config = tiny_config()
    path = save_checkpoint(storage / "egoformer_model" / "checkpoints" / "untrained.pt", EgoFormer(config), config, 0)
    return EgoFormerModel(checkpoint_path=str(path.resolve()), config=config.to_dict(), train_clips=["tagging_s01"],
                          history=[], samples=0, root_height_m=0.9, seconds=0.0, device="cpu", parameters=0)


@pytest.fixture(scope="module")
def materialized(tmp_path_factory):
    torch.set_num_threads(1)
    storage = tmp_path_factory.mktemp("storage")
    keys = discover_captures(DATA)
    poses = dg.AssetSpec("camera_poses", partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
    model = dg.AssetSpec("egoformer_model").with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
    tracks = dg.AssetSpec("egoformer_tracks", partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
    write_product(_untrained_model(storage), storage / "egoformer_model.parquet")
    resources = build_resources(data_root=DATA, storage_root=storage)
    per_clip = {}
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, list(keys))
        for key, folder in keys.items():
            write_product(camera_poses_from_ground_truth(folder), storage / "camera_poses" / f"{key}.parquet")
            per_clip[key] = dg.materialize([clip_manifest, poses, model, egoformer_tracks], instance=instance,
                                           partition_key=key, resources=resources, raise_on_error=False)
        table = dg.materialize([tracks, tracking_benchmark], instance=instance, resources=resources,
                               raise_on_error=False)
    return storage, keys, per_clip, table


def test_the_test_clip_is_tracked_by_every_tracker_and_the_train_clip_skipped(materialized):
    storage, keys, per_clip, _ = materialized
    assert sorted(keys) == ["fencing_s02", "tagging_s01"]
    for key, result in per_clip.items():
        assert result.success, key
        check = {e.asset_check_key.name: e for e in result.get_asset_check_evaluations()}["every_tracker_tracked"]
        assert check.passed, (key, check.metadata)
    train = read_product(storage / "egoformer_tracks" / "tagging_s01.parquet")
    assert isinstance(train, EgoTracks) and train.num_rows == 0 and train.skipped == "train clip"
    meta_train = per_clip["tagging_s01"].asset_materializations_for_node("egoformer_tracks")[0].metadata
    assert meta_train["skipped"].value == "train clip"

    tracks = read_product(storage / "egoformer_tracks" / "fencing_s02.parquet")
    assert tracks.skipped == "" and tracks.trackers == LABELS
    assert sorted({k.split("/")[1] for k in tracks.runs}) == ["aria01", "aria02", "aria03"]
    for name in LABELS:
        assert (tracks.tracker == name).sum() > 50, name  # a 60-frame clip with 2 people in view
    assert np.isfinite(tracks.root_world[tracks.tracker == "ground_contact"]).all(axis=1).mean() > 0.8
    meta = per_clip["fencing_s02"].asset_materializations_for_node("egoformer_tracks")[0].metadata
    rows = {r["label"]: r for r in evaluate_ego_tracks(tracks)}
    # the asset's gt_* figures are the evaluation of its own product
    assert meta["gt_ground_contact_IDF1"].value == pytest.approx(rows["ground_contact"]["IDF1"])
    assert meta["gt_ground_contact_ego_IDF1"].value == pytest.approx(rows["ground_contact+ego"]["IDF1"])
    assert meta["gt_bytetrack_IDs"].value == rows["bytetrack"]["IDs"]
    assert meta["egoformer_rows"].value == int((tracks.tracker == "egoformer").sum())


def test_the_benchmark_table_covers_the_test_clip(materialized):
    storage, _, _, result = materialized
    assert result.success
    bench = read_product(storage / "tracking_benchmark.parquet")
    assert isinstance(bench, TrackingBenchmark) and bench.clips == ["fencing_s02"]
    names = ["SORT", "ByteTrack", "ground-contact baseline", "EgoFormer"]
    assert bench.name.tolist() == names + names
    assert bench.tracker.tolist() == TRACKERS + TRACKERS
    assert bench.setting.tolist() == ["none"] * 4 + ["ego_motion"] * 4
    tracks = read_product(storage / "egoformer_tracks" / "fencing_s02.parquet")
    expected = {(r["tracker"], r["setting"]): r for r in evaluate_ego_tracks(tracks)}
    for i, key in enumerate(zip(bench.tracker, bench.setting)):
        assert bench.IDF1[i] == pytest.approx(expected[key]["IDF1"]) and bench.IDs[i] == expected[key]["IDs"]
    est = bench.estimator_instances_per_s
    assert np.isnan(est[[0, 1, 4, 5]]).all() and (est[[2, 3, 6, 7]] > 0).all()
    meta = result.asset_materializations_for_node("tracking_benchmark")[0].metadata
    assert "| ground-contact baseline | no |" in meta["table"].value and meta["clips"].value == 1
    assert "| SORT | yes |" in meta["table"].value
    assert meta["ground_contact_IDF1"].value == pytest.approx(bench.IDF1[2])
    assert meta["ground_contact_ego_IDF1"].value == pytest.approx(bench.IDF1[6])
    check = {e.asset_check_key.name: e for e in result.get_asset_check_evaluations()}
    assert check["every_tracker_on_every_test_clip"].passed


def test_eh_report_tracking_prints_the_benchmark_product(materialized):
    import json

    from typer.testing import CliRunner

    from eh_assets.cli import app

    storage, *_ = materialized
    bench = read_product(storage / "tracking_benchmark.parquet")
    out = CliRunner().invoke(app, ["report", "tracking", "--json", "--storage-root", str(storage)])
    assert out.exit_code == 0, out.output
    rows = json.loads(out.stdout)
    assert [(r["tracker"], r["setting"]) for r in rows] == list(zip(bench.tracker.tolist(), bench.setting.tolist()))
    assert set(rows[0]) == {"tracker", "setting", "name", "IDF1", "MOTA", "MOTP", "FP", "FN", "IDs", "Rcll", "Prcn", "HOTA"}
    for r, idf1, mota, fn in zip(rows, bench.IDF1, bench.MOTA, bench.FN):
        assert r["IDF1"] == pytest.approx(idf1) and r["MOTA"] == pytest.approx(mota) and r["FN"] == fn
    table = CliRunner().invoke(app, ["report", "tracking", "--storage-root", str(storage)])
    assert table.exit_code == 0 and f"| SORT | no | {100 * bench.IDF1[0]:.1f} |" in table.stdout
    missing = CliRunner().invoke(app, ["report", "tracking", "--json", "--storage-root", str(storage / "nowhere")])
    assert missing.exit_code == 2 and "tracking_benchmark.parquet not found" in missing.output

