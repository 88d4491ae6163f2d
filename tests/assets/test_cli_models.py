"""`eh models`, `eh detect` and `eh annotate --estimators / --reuse`: the commands the shipped
estimators add, on real photos (../shared/realdata/coco_people) and the real asset definitions."""

from __future__ import annotations

import json
from pathlib import Path

import dagster as dg
import pytest
from typer.testing import CliRunner

from eh_assets.cli import app
from eh_core.model_files import MODELS, install_models, model_path

runner = CliRunner()


@pytest.fixture(scope="module")
def models():
    install_models()


def test_models_list_shows_each_file_and_its_status(tmp_path, models):
    result = runner.invoke(app, ["models", "list", "--dir", str(tmp_path)])
    assert result.exit_code == 0
    for name in MODELS:
        assert name in result.output
    assert result.output.count("missing") == len(MODELS)
    (tmp_path / "pose_detection.tflite").write_bytes(model_path("pose_detection.tflite").read_bytes())
    result = runner.invoke(app, ["models", "list", "--dir", str(tmp_path)])
    assert "pose_detection.tflite      ok" in result.output and result.output.count("missing") == 1


def test_models_install_from_a_wheel_on_disk_then_keeps_them(tmp_path, models):
    import zipfile

    wheel = tmp_path / "mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for spec in MODELS.values():
            z.writestr(spec.member, model_path(spec.name).read_bytes())
    target = tmp_path / "models"
    result = runner.invoke(app, ["models", "install", "--dir", str(target), "--wheel", str(wheel)])
    assert result.exit_code == 0, result.output
    assert result.output.count("installed from") == len(MODELS)
    again = runner.invoke(app, ["models", "install", "--dir", str(target), "--wheel", str(tmp_path / "gone.whl")])
    assert again.exit_code == 0 and again.output.count("already installed") == len(MODELS)


def test_detect_json_on_real_photos(realdata, models, tmp_path):
    photos = sorted((realdata / "coco_people").glob("*.jpg"))
    result = runner.invoke(app, ["detect", *map(str, photos), "--json", "--draw", str(tmp_path / "drawn")])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output.strip().splitlines()[-1])
    assert [im["file"] for im in doc["images"]] == [p.name for p in photos]
    persons = [p for im in doc["images"] for p in im["persons"]]
    assert len(persons) >= 8  # 10 of the 14 labelled people are found (IoU >= 0.5)
    for p in persons:
        assert set(p) == {"box", "score", "keypoints"}
        assert len(p["keypoints"]) == 17 and all(len(k) == 3 for k in p["keypoints"])
        x1, y1, x2, y2 = p["box"]
        assert 0 <= x1 < x2 and 0 <= y1 < y2 and 0 < p["score"] <= 1
    assert sorted(f.name for f in (tmp_path / "drawn").iterdir()) == sorted(f"{p.stem}.png" for p in photos)


def test_detect_with_boxes_gives_one_person_per_annotation_in_file_order(realdata, models):
    coco = realdata / "coco_people" / "test_coco.json"
    data = json.loads(coco.read_text())
    image = next(im for im in data["images"] if sum(a["image_id"] == im["id"] for a in data["annotations"]) >= 3)
    anns = [a for a in data["annotations"] if a["image_id"] == image["id"]]
    result = runner.invoke(app, ["detect", str(realdata / "coco_people" / image["file_name"]), "--json", "--boxes", str(coco)])
    assert result.exit_code == 0, result.output
    persons = json.loads(result.output.strip().splitlines()[-1])["images"][0]["persons"]
    assert [p["annotation_id"] for p in persons] == [a["id"] for a in anns]
    for p, a in zip(persons, anns):  # COCO convention both ways: the box comes back as given
        x, y, w, h = a["bbox"]
        assert p["box"] == pytest.approx([x, y, x + w, y + h], abs=0.01)


def test_detect_bad_input_names_the_file(tmp_path, models):
    bad = tmp_path / "not-an-image.jpg"
    bad.write_text("hello")
    result = runner.invoke(app, ["detect", str(bad)])
    assert result.exit_code == 1 and f"{bad}: cannot be read as an image" in result.output
    boxes = tmp_path / "boxes.json"
    boxes.write_text("{}")
    result = runner.invoke(app, ["detect", str(bad), "--boxes", str(boxes)])
    assert result.exit_code == 1 and f"{boxes}: not a COCO file" in result.output
    result = runner.invoke(app, ["detect", str(bad), "--model-dir", str(tmp_path / "none")])
    assert result.exit_code == 1 and "pose_detection.tflite: model file not found" in result.output


def test_annotate_estimators_sets_every_estimator_config_and_reuse_copies_only_upstream(tmp_path):
    from eh_assets.cli.annotate_runner import _estimator_ops, _ops_of, _reuse_upstream, annotation_assets
    from eh_assets.definitions import build_resources
    from eh_assets.defs.io_manager import product_path

    assets = [a for a in annotation_assets() if isinstance(a, dg.AssetsDefinition)]
    assert _estimator_ops(assets, "blazepose") == {"boxes_2d": {"config": {"detector": "blazepose"}},
                                                   "poses_2d": {"config": {"estimator": "blazepose"}},
                                                   "cylinders": {"config": {"detector": "blazepose"}}}
    assert "cylinders" not in _estimator_ops(assets, "onnx")  # no ONNX path for exo-only people
    old, new = tmp_path / "old", tmp_path / "new"
    for name in ("clip_manifest", "camera_poses", "cylinders", "boxes_2d", "poses_2d"):
        path = product_path(old, dg.AssetKey(name), "clip")
        path.parent.mkdir(parents=True)
        path.write_bytes(name.encode())
    remaining = _reuse_upstream(assets, old, build_resources(storage_root=new), "clip")
    names = {k.to_user_string() for a in remaining for k in a.keys}
    assert {"boxes_2d", "poses_2d", "poses_3d"} <= names and not names & {"clip_manifest", "camera_poses", "cylinders"}
    assert product_path(new, dg.AssetKey("camera_poses"), "clip").read_bytes() == b"camera_poses"
    assert not product_path(new, dg.AssetKey("boxes_2d"), "clip").exists()  # made again, never copied
    # the run of what remains gets op config only for the ops it runs (cylinders was copied)
    config = _ops_of({"loggers": {}, "ops": _estimator_ops(assets, "blazepose")}, remaining)
    assert set(config["ops"]) == {"boxes_2d", "poses_2d"}


def test_annotate_refuses_an_unknown_estimator(tmp_path):
    result = runner.invoke(app, ["annotate", str(tmp_path), "--estimators", "yolo"])
    assert result.exit_code == 2 and "--estimators must be one of auto, simulated, blazepose, onnx" in result.output


def test_summary_names_the_estimator_of_each_product():
    from eh_assets.cli.annotate_runner import _figures

    figures = _figures({"proposals": dg.MetadataValue.int(3), "detector": dg.MetadataValue.text("blazepose:x"),
                        **{f"f{i}": dg.MetadataValue.float(1.0) for i in range(8)}})
    assert list(figures)[0] == "detector" and figures["detector"] == "blazepose:x"
    assert sum(not isinstance(v, str) for v in figures.values()) == 6


def test_detect_without_json_prints_a_table(realdata, models):
    photo = realdata / "coco_people" / "000000000785.jpg"
    result = runner.invoke(app, ["detect", str(photo), "--tiles", "0"])
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.output.splitlines() if ln.startswith(photo.name)]
    assert lines and lines[0].split()[1] == "0" and lines[0].rstrip().endswith("/17")
