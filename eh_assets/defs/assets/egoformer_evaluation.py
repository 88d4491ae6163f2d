"""``egoformer_evaluation``: the trained EgoFormer scored on every ``test`` clip's annotations --
BEV accuracy and root x-z error per clip and over all of them (paper sec. 5)."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

from pathlib import Path

import dagster as dg
import torch
from pydantic import Field

from eh_assets.defs.assets._clip_asset import OWNERS, PRODUCT_IO_MANAGER_KEY
from eh_assets.cli.instance import GPU_POOL
from eh_assets.defs.metadata import markdown_table
from eh_assets.progress import timed
from eh_core.boxes import Boxes2D
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.meshes import Meshes
from eh_core.poses import Poses2D, Poses3DRefined
from eh_models.annotation_dataset import body_vector_size, build_annotation_dataset
from eh_models.evaluation import ALL, EgoFormerEvaluation, evaluate_test_clips
from eh_models.model_product import EgoFormerModel

EGOFORMER_GROUP = "egoformer"
CHECK_SCORED = "every_test_clip_scored"
_ALL = dg.AllPartitionMapping()
_UPSTREAM = ("clip_manifest", "camera_poses", "boxes_2d", "poses_2d", "poses_3d_refined", "meshes")


class EgoFormerEvaluationConfig(dg.Config):
    device: str = Field("auto", description="Torch device for scoring: 'auto' (CUDA when available, else CPU), 'cpu', 'cuda'.")
    batch_size: int = Field(64, description="Instances per forward pass (the figures do not depend on it).")


@dg.asset(
    group_name=EGOFORMER_GROUP, owners=OWNERS, io_manager_key=PRODUCT_IO_MANAGER_KEY, code_version="1",
    kinds={"python", "parquet", "pytorch"}, pool=GPU_POOL,
    ins={**{name: dg.AssetIn(name, partition_mapping=_ALL) for name in _UPSTREAM},
         "egoformer_model": dg.AssetIn("egoformer_model")},
    check_specs=[dg.AssetCheckSpec(CHECK_SCORED, asset="egoformer_evaluation",
                                   description="Every test clip had instances to score.")],
)
@timed  # start / end lines, stage progress (eh_assets.progress)
def egoformer_evaluation(context: dg.AssetExecutionContext, config: EgoFormerEvaluationConfig,
                         clip_manifest: dict[str, ClipManifest], camera_poses: dict[str, CameraPoses],
                         boxes_2d: dict[str, Boxes2D], poses_2d: dict[str, Poses2D],
                         poses_3d_refined: dict[str, Poses3DRefined], meshes: dict[str, Meshes],
                         egoformer_model: EgoFormerModel):
    """Held-out BEV accuracy (decoded bin within one bin in p and q) and median root x-z error of
    ``egoformer_model`` on every visible ego RGB box of the test clips, targets from their
    annotation products (eh_models.evaluation); one table row per clip and one over all."""
    estimator = egoformer_model.root_estimator(device=config.device)
    model, model_config = estimator.model, estimator.model.config
    tests = sorted(c for c, m in clip_manifest.items() if m.split == "test")
    datasets = {}
    for c in tests:
        body = meshes.get(c)
        if body is not None and (body.num_rows == 0 or body_vector_size(body) != model_config.num_body_params):
            body = None  # no body targets of the model's size: score BEV and pose, body loss over none
        datasets[c] = build_annotation_dataset(Path(clip_manifest[c].root), clip_manifest[c], camera_poses[c],
                                               boxes_2d[c], poses_3d_refined[c], poses_2d[c], body, model_config)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small batches on shared CPU cores
    try:
        result = evaluate_test_clips(model, datasets, train_clips=egoformer_model.train_clips,
                                     checkpoint=egoformer_model.checkpoint_path, batch_size=config.batch_size)
    finally:
        torch.set_num_threads(threads)
    metadata: dict[str, object] = {
        "test_clips": len(tests), "train_clip_keys": ", ".join(egoformer_model.train_clips),
        "table": markdown_table(["clip", "samples", "BEV acc", "root x-z median (m)", "loss total"], [
            [str(c), int(n), f"{a:.3f}", f"{e:.3f}", f"{lt:.4f}"] for c, n, a, e, lt in
            zip(result.clip, result.samples, result.bev_acc, result.root_xz_median_m, result.loss_total)]),
        "unscored": ", ".join(f"{c} ({why})" for c, why in result.unscored.items()) or "-",
    }
    if ALL in result.clip:
        overall = result.row(ALL)
        metadata.update(samples=overall["samples"], bev_acc=overall["bev_acc"],
                        root_xz_median_m=overall["root_xz_median_m"])
    for c in result.clip:
        if c != ALL:
            row = result.row(str(c))
            metadata[f"{c}_bev_acc"] = row["bev_acc"]
            metadata[f"{c}_root_xz_median_m"] = row["root_xz_median_m"]
    yield dg.Output(result, metadata=metadata)
    yield dg.AssetCheckResult(check_name=CHECK_SCORED, passed=bool(tests) and not result.unscored,
                              severity=dg.AssetCheckSeverity.WARN,
                              metadata={"test_clips": len(tests), "unscored": len(result.unscored)})
