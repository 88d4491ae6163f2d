"""``egoformer_model`` materialized by Dagster over every partition of its upstream products: it
trains on the train clips only, stores its checkpoint under the storage root, and reports losses.

Upstream products are written through the IO manager from the eh_core functions the annotation
assets call (test_egoformer_dataset.sample_products); meshes: a stand-in with the real class."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import dagster as dg
import pytest

from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.assets.egoformer_model import CHECK_LOSS, EGOFORMER_GROUP, egoformer_model
from eh_assets.definitions import build_resources, defs
from eh_assets.defs.io_manager import read_product, write_product
from eh_assets.defs.partitions import CLIPS, clips_partitions
from eh_models.egoformer import load_checkpoint
from eh_models.model_product import EgoFormerModel

from annotation_products import CLIP, EGOFORMER_UPSTREAM as UPSTREAM, materialize_egoformer, sample_products, stand_in_meshes

EPOCHS = 2


@pytest.fixture(scope="module")
def products():
    out = sample_products()
    out["meshes"] = stand_in_meshes(out["poses_3d_refined"])
    return out


@pytest.fixture(scope="module")
def materialized(products, tmp_path_factory):
    storage = tmp_path_factory.mktemp("storage")
    # A second partition, split "test", with the same products: the model must leave it out.
    test_products = dict(products, clip_manifest=dataclasses.replace(products["clip_manifest"], clip="other_clip",
                                                                     split="test"))
    result = materialize_egoformer([egoformer_model], {"tagging_s01": products, "other_clip": test_products},
                                   storage, {"ops": {"egoformer_model": {"config": {"epochs": EPOCHS}}}})
    return storage, result, products


def test_egoformer_model_trains_on_the_train_clips_and_stores_its_checkpoint(materialized):
    storage, result, products = materialized
    assert result.success
    model = read_product(storage / "egoformer_model.parquet")
    assert isinstance(model, EgoFormerModel)
    assert model.train_clips == ["tagging_s01"]  # other_clip is a test clip
    path = Path(model.checkpoint_path)
    assert path.is_absolute() and path.parent == storage / "egoformer_model" / "checkpoints" and path.suffix == ".pt"
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no per-epoch work files left behind
    network, payload = load_checkpoint(path)
    assert payload["epoch"] == EPOCHS and payload["train_clips"] == ["tagging_s01"]
    assert payload["root_height_m"] == pytest.approx(model.root_height_m)
    # meshes present: the body vector is sized to them (3 shape + 6D orientation + 2 x 6D pose)
    assert network.config.num_body_params == 21 == model.config["num_body_params"]
    assert sum(p.numel() for p in network.parameters()) == model.parameters
    boxes = products["boxes_2d"]
    ego_visible = int((boxes.visible & [str(v).endswith("/rgb") for v in boxes.view]).sum())
    assert model.samples == ego_visible


def test_metadata_has_the_loss_history_and_the_check_passes(materialized):
    _, result, _ = materialized
    meta = result.asset_materializations_for_node("egoformer_model")[0].metadata
    assert meta["epochs"].value == EPOCHS and meta["train_clips"].value == 1
    table = meta["history"].value
    assert table.count("\n") == EPOCHS + 1 and "loss_total" in table  # header, rule, one row per epoch
    for name in ("loss_total_final", "loss_bev_final", "loss_pose_final", "loss_body_final", "seconds", "samples"):
        assert isinstance(meta[name].value, (int, float)), name
    assert meta["body_targets"].value > 0  # every other stand-in mesh row is valid
    assert meta["loss_total_final"].value < meta["loss_total_first"].value
    (check,) = result.get_asset_check_evaluations()
    assert check.check_name == CHECK_LOSS and check.passed


def test_the_asset_is_wired_as_the_contract_says():
    graph = defs.resolve_asset_graph()
    node = graph.get(dg.AssetKey("egoformer_model"))
    assert node.group_name == EGOFORMER_GROUP and node.partitions_def is None
    assert {k.to_user_string() for k in node.parent_keys} == set(UPSTREAM)
    assets_def = graph.assets_def_for_key(node.key)
    assert assets_def.op.pool == "gpu"
    for parent in node.parent_keys:
        mapping = assets_def.get_partition_mapping_for_dep(parent)
        assert isinstance(mapping, dg.AllPartitionMapping), parent


def test_no_train_clip_is_a_clear_error(products, tmp_path):
    manifest = dataclasses.replace(products["clip_manifest"], split="test")
    for name in UPSTREAM:
        write_product(manifest if name == "clip_manifest" else products[name], tmp_path / name / "only.parquet")
    sources = [dg.AssetSpec(n, partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)
               for n in UPSTREAM]
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, ["only"])
        result = dg.materialize([*sources, egoformer_model], instance=instance, selection=[egoformer_model.key],
                                resources=build_resources(data_root=CLIP.parent, storage_root=tmp_path),
                                raise_on_error=False)
    assert not result.success
    (failure,) = result.get_step_failure_events()
    assert "no clip has split 'train' (clips: ['only'])" in str(failure.step_failure_data.error)
    assert not (tmp_path / "egoformer_model.parquet").exists()


def test_real_keypoint_photos_mix_into_the_pose_training(products, realdata, tmp_path):
    result = materialize_egoformer([egoformer_model], {"tagging_s01": products}, tmp_path, {"ops": {"egoformer_model": {
        "config": {"epochs": 1, "pose_photos": str(realdata), "pose_photo_sets": ["coco"]}}}})
    assert result.success
    meta = result.asset_materializations_for_node("egoformer_model")[0].metadata
    boxes = products["boxes_2d"]
    ego_visible = int((boxes.visible & [str(v).endswith("/rgb") for v in boxes.view]).sum())
    assert meta["pose_photo_people"].value == 12  # the COCO val2017 people with labelled joints
    assert read_product(tmp_path / "egoformer_model.parquet").samples == ego_visible + 12
