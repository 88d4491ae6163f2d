"""cylinders + boxes_2d materialized by Dagster on a tiny synthetic clip, and
``eh eval annotation CLIP_DIR --json`` on the stored products."""

from __future__ import annotations

import json
from pathlib import Path

import dagster as dg
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.assets.boxes_2d import boxes_2d
from eh_assets.defs.assets.cylinders import cylinders
from eh_assets.defs.assets.manifest import clip_manifest
from eh_assets.cli.eval_annotation import annotation
from eh_assets.definitions import build_resources
from eh_assets.defs.io_manager import read_product, write_product
from eh_assets.defs.partitions import CLIPS, clips_partitions
from eh_core.boxes import Boxes2D
from eh_core.camera_poses import camera_poses_from_ground_truth
from eh_core.capture import discover_captures
from eh_core.evaluation.boxes import evaluate_boxes

CLIP = "tiny_tagging"


@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    from eh_core.synth import synthesize

    root = tmp_path_factory.mktemp("data")
    synthesize(root / CLIP, "tagging", seed=11, frames=3, people=2, exo=4, size="tiny")
    return root


@pytest.fixture(scope="module")
def materialized(data_root, tmp_path_factory):
    """Storage after clip_manifest + cylinders + boxes_2d; camera_poses is the gt oracle written
    through the IO manager (the SfM asset is too slow for a test)."""
    storage = tmp_path_factory.mktemp("storage")
    (key,) = discover_captures(data_root)
    write_product(camera_poses_from_ground_truth(data_root / CLIP), storage / "camera_poses" / f"{key}.parquet")
    camera_poses_source = dg.AssetSpec("camera_poses", partitions_def=clips_partitions).with_io_manager_key(
        PRODUCT_IO_MANAGER_KEY)
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, [key])
        result = dg.materialize([clip_manifest, camera_poses_source, cylinders, boxes_2d], instance=instance,
                                partition_key=key, raise_on_error=False,
                                resources=build_resources(data_root=data_root, storage_root=storage))
    return key, storage, result


def test_assets_materialize_with_checks_metadata_and_thumbnail(materialized, data_root):
    key, storage, result = materialized
    assert result.success
    boxes = read_product(storage / "boxes_2d" / f"{key}.parquet")
    assert isinstance(boxes, Boxes2D) and boxes.num_rows > 0 and boxes.matched.any()
    checks = {e.asset_check_key.name: e for e in result.get_asset_check_evaluations()}
    assert set(checks) == {"plausible_heights", "every_wearer_every_frame", "detector_coverage",
                           "gt_mean_iou", "gt_id_accuracy", "images_valid"}  # images_valid: clip_manifest's
    assert checks["plausible_heights"].passed and checks["every_wearer_every_frame"].passed
    assert checks["gt_id_accuracy"].passed  # ids are wearer ids: exact with gt poses
    # gt/ comparisons are evaluations (docs/checks.md): WARN, with their figure and bar in the metadata
    assert checks["gt_mean_iou"].severity == dg.AssetCheckSeverity.WARN
    ids = checks["gt_id_accuracy"].metadata
    assert ids["bar"].value == "box_id_accuracy >= 0.99"
    assert ids["result"].value.startswith(f"box_id_accuracy={ids['box_id_accuracy'].value:.4g} (>= 0.99")
    heights = checks["plausible_heights"].metadata
    assert heights["height_m_max"].value <= 3.399 and "height_m_min" in heights["result"].value
    meta = result.asset_materializations_for_node("boxes_2d")[0].metadata
    assert meta["gt_box_id_accuracy"].value == 1.0
    assert meta["proposals"].value == boxes.num_rows and meta["matched"].value == int(boxes.matched.sum())
    thumb = meta["thumbnail"].value
    assert "data:image/png;base64," in thumb and len(thumb) < 100_000  # keeps the event log small
    # the stored figures are those of a fresh evaluation of the stored product
    assert meta["gt_box_iou_mean"].value == pytest.approx(evaluate_boxes(boxes, data_root / CLIP)["box_iou_mean"])


def test_eval_annotation_prints_one_json_object(materialized, data_root):
    key, storage, result = materialized
    app = typer.Typer()
    app.command()(annotation)
    app.command("noop")(lambda: None)  # two commands: typer keeps the command name
    run = CliRunner().invoke(app, ["annotation", str(data_root / CLIP), "--json", "--storage-root", str(storage),
                                   "--clip", key])
    assert run.exit_code == 0, run.output
    scores = json.loads(run.stdout)
    assert scores["box_id_accuracy"] == 1.0
    assert 0.0 < scores["box_iou_mean"] <= 1.0 and scores["box_gt_count"] > 0
    camera_keys = {"camera_rotation_error_deg_median", "camera_position_error_m_median",
                   "ego_rotation_error_deg_max", "ego_position_error_m_max"}
    if camera_keys & set(scores):  # the camera-poses evaluator: the gt oracle has no error
        assert scores["camera_rotation_error_deg_median"] == pytest.approx(0.0, abs=1e-6)
    # a clip without products is an error, not an empty object
    empty = CliRunner().invoke(app, ["annotation", str(data_root / CLIP), "--json", "--storage-root",
                                     str(storage / "nothing"), "--clip", key])
    assert empty.exit_code == 1 and "no evaluable product" in empty.output


def test_evaluate_boxes_scores_a_perturbed_copy_of_the_truth(data_root):
    from eh_core.capture.groundtruth import read_ground_truth

    gt = read_ground_truth(data_root / CLIP).boxes2d
    ok = np.all(np.isfinite(gt.box_visible), axis=1)
    box = gt.box_visible[ok].astype(np.float64)
    n = len(box)
    person = gt.person_id[ok].copy()
    person[0] = 99  # one wrong id
    shifted = box.copy()
    shifted[:, [0, 2]] += 0.1 * (box[:, 2] - box[:, 0])[:, None]  # 10 % sideways: IoU 0.9 / 1.1
    est = Boxes2D(view=gt.view[ok], frame=gt.frame[ok], person=person, x1=shifted[:, 0], y1=shifted[:, 1],
                  x2=shifted[:, 2], y2=shifted[:, 3], proposal=shifted, score=np.ones(n),
                  detection_score=np.ones(n), match_iou=np.ones(n), source=np.full(n, "refined"),
                  matched=np.ones(n, bool), depth=np.ones(n), occlusion=np.zeros(n), in_image=np.ones(n),
                  visible=np.ones(n, bool), head=np.full((n, 2), np.nan), detector="test", settings={})
    scores = evaluate_boxes(est, data_root / CLIP)
    assert scores["box_iou_mean"] == pytest.approx(0.9 / 1.1, abs=1e-6)  # exact up to float32 GT boxes
    assert scores["box_id_accuracy"] == pytest.approx(1 - 1 / n)
    assert scores["box_recall"] == 1.0 and scores["box_precision"] == 1.0
