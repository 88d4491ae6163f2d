"""The release in the Dagster layer: ``eh annotate --sequence-config``, the optional
``release_annotations`` asset and ``eh eval annotation --against release``."""

from __future__ import annotations

import json
from pathlib import Path

import dagster as dg
import numpy as np
import typer
from capture_factory import write_capture
from typer.testing import CliRunner

from eh_assets.cli.annotate_runner import annotate_clips
from eh_assets.cli.eval_annotation import annotation
from eh_assets.definitions import build_resources
from eh_assets.defs.assets.boxes_2d import boxes_2d
from eh_assets.defs.assets.cylinders import cylinders
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.defs.assets.release_annotations import release_annotations
from eh_assets.defs.io_manager import read_product, write_product
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.synth import synthesize


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command()(annotation)
    app.command("noop")(lambda: None)  # two commands: typer keeps the command name
    return app


def test_sequence_config_reaches_the_manifest_and_release_annotations_is_optional(tmp_path):
    root = tmp_path / "data"
    write_capture(root / "001_tagging", exo_cameras=3, aria_devices=2, write_metadata=False,
                  with_mps=False, with_colmap=False)
    config = tmp_path / "001_tagging.yaml"
    config.write_text("SEQUENCE: '001_tagging'\nINVALID_EXOS: ['cam02']\n")
    storage = tmp_path / "storage"
    with dg.instance_for_test() as instance:
        outcomes = annotate_clips(instance, root, ["001_tagging"], assets=[clip_manifest, release_annotations],
                                  checks=[], resources=build_resources(data_root=root, storage_root=storage),
                                  sequence_config=config)
    status = {o.asset: o.status for o in outcomes}
    assert status == {"clip_manifest": "materialized", "clip_manifest:images_valid": "passed",
                      "release_annotations": "absent"}, outcomes
    assert all(o.ok for o in outcomes)  # no processed_data: nothing to read, not a failure
    manifest = read_product(storage / "clip_manifest" / "001_tagging.parquet")
    assert manifest.exo_cameras == ["cam01", "cam03"] and manifest.sequence_config["path"] == str(config)
    assert not (storage / "release_annotations").exists()


def test_against_release_on_a_release_layout_clip(tmp_path):
    """A tiny release-layout clip: its processed_data is its gt/, so our boxes score the same
    against both; without processed_data, --against release is an error naming the folder."""
    root = tmp_path / "data"
    synthesize(root / "001_tagging", "tagging", seed=11, frames=3, people=2, exo=4, size="tiny", layout="release")
    storage = tmp_path / "storage"
    write_product(camera_poses_from_ground_truth(root / "001_tagging"), storage / "camera_poses" / "001_tagging.parquet")
    source = dg.AssetSpec("camera_poses", partitions_def=clip_manifest.partitions_def).with_io_manager_key(
        "product_io_manager")
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions("clips", ["001_tagging"])
        result = dg.materialize([clip_manifest, source, cylinders, boxes_2d, release_annotations], instance=instance,
                                partition_key="001_tagging", resources=build_resources(data_root=root, storage_root=storage))
    assert result.success
    stored = read_product(storage / "release_annotations" / "001_tagging.parquet")
    assert stored.counts["bboxes"] > 0 and stored.anchor == "aria01"
    args = ["annotation", str(root / "001_tagging"), "--json", "--storage-root", str(storage)]
    gt = json.loads(CliRunner().invoke(_app(), args).stdout)
    run = CliRunner().invoke(_app(), [*args, "--against", "release"])
    assert run.exit_code == 0, run.output
    release = json.loads(run.stdout)
    assert set(release) == set(gt)
    for key in ("box_iou_mean", "box_id_accuracy", "box_recall", "box_precision"):
        assert np.isclose(release[key], gt[key], rtol=1e-9), key
    assert release["camera_rotation_error_deg_median"] is None  # not in processed_data: JSON null
    # the stored product is not needed: without it the folder is read
    (storage / "release_annotations" / "001_tagging.parquet").unlink()
    again = json.loads(CliRunner().invoke(_app(), [*args, "--against", "release"]).stdout)
    assert again["box_iou_mean"] == release["box_iou_mean"]
    bogus = CliRunner().invoke(_app(), [*args, "--against", "moon"])
    assert bogus.exit_code == 2 and "--against must be one of gt, release" in bogus.output
    # a clip without processed_data
    other = write_capture(root / "002_tagging", with_mps=False, with_colmap=False)
    missing = CliRunner().invoke(_app(), ["annotation", str(other.root), "--json", "--storage-root", str(storage),
                                          "--against", "release", "--clip", "001_tagging"])
    assert missing.exit_code == 2 and "processed_data" in missing.output and "no release annotations" in missing.output
    assert Path(other.root).is_dir()
