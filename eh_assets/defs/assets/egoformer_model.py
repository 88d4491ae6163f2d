"""``egoformer_model``: EgoFormer trained on the annotation products of every ``train`` clip
(paper sec. 4-5). One unpartitioned asset over all clip partitions; the checkpoint is stored
under ``<storage>/egoformer_model/checkpoints/<hash>.pt`` and the product records where."""

# No `from __future__ import annotations`: Dagster reads the context / config annotations at runtime.

from pathlib import Path
from typing import Optional

import dagster as dg
import torch
from pydantic import Field

from eh_assets.defs.executors import GPU_RESOURCES, HEAVY_RETRY
from eh_assets.defs.assets._clip_asset import OWNERS, PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.checks import Bar, bar_check
from eh_assets.defs.io_manager import asset_folder
from eh_assets.defs.metadata import markdown_table
from eh_assets.progress import timed
from eh_core.boxes import Boxes2D
from eh_core.camera_poses import CameraPoses
from eh_core.capture import ClipManifest
from eh_core.meshes import Meshes
from eh_core.poses import Poses2D, Poses3DRefined
from eh_models.annotation_dataset import ConcatEgoFormerDataset, body_params_for, build_annotation_dataset
from eh_models.model_product import HISTORY_LOSSES, EgoFormerModel, loss_dropped, preset_config, train_model_product
from eh_models.photo_dataset import KeypointPhotoDataset, PoseMixDataset, photo_people
from eh_models.root_estimator import resolve_device
from eh_models.train import evaluate

EGOFORMER_GROUP = "egoformer"
CHECK_LOSS = "loss_decreased"
_ALL = dg.AllPartitionMapping()
DEFAULT_EPOCHS = {"tiny": 40, "paper": None}  # None: the preset's own (paper: 210)
_UPSTREAM = ("clip_manifest", "camera_poses", "boxes_2d", "poses_2d", "poses_3d_refined", "meshes")


class EgoFormerModelConfig(dg.Config):
    preset: str = Field("tiny", description="'tiny': 2 blocks, D 64, 64x48 input, trains in about a minute on CPU "
                                            "(CI, `make run`); 'paper': the paper's recipe (3 x ViT-Base, 256x192, "
                                            "210 epochs, AdamW 5e-4, x0.1 at 170/200), for a GPU.")
    epochs: Optional[int] = Field(None, description="Epochs; the lr milestones scale with it (170/210 and 200/210). "
                                                    "None: tiny 40 (measured on tagging_s01: ~80 s on the shared CPU, "
                                                    "fits the training set; held-out BEV accuracy 0.57 on fencing_s02 "
                                                    "against 0.08 after tiny_config's 12), paper 210.")
    batch_size: Optional[int] = Field(None, description="Instances per step (None: the preset's: tiny 32, paper 64).")
    lr: Optional[float] = Field(None, description="AdamW learning rate (None: the preset's: tiny 2e-3, paper 5e-4).")
    image_height: Optional[int] = Field(None, description="Input H, a multiple of 16 (None: tiny 64, paper 256).")
    image_width: Optional[int] = Field(None, description="Input W, a multiple of 16 (None: tiny 48, paper 192).")
    seed: int = Field(0, description="Seed of initialisation and data order (training is deterministic per seed).")
    device: str = Field("auto", description="Torch device for training: 'auto' (CUDA when available, else CPU), "
                                            "'cpu', 'cuda' or 'cuda:N'.")
    fusion: str = Field("sum", description="Stream fusion: 'sum' (the paper's eqs. 4-5: F_left + F_rgb + F_right + "
                                           "F_bbox + F_instance) or 'concat' (our earlier variant: view embeddings + "
                                           "a transformer block over the concatenated tokens; docs/egoformer.md).")
    pose_photos: str = Field("", description="Real keypoint photos mixed into the 2D-pose training (the paper mixes "
                                             "COCO in): a folder laid out as ../shared/realdata (eh_core.realdata."
                                             "keypoint_sets); '' : none. Pose targets only, no BEV / body loss.")
    pose_photo_sets: list[str] = Field(["coco", "crowdpose", "aic", "posetrack18"],
                                       description="Keypoint sets of pose_photos to mix in.")
    mae_checkpoint: str = Field("", description="Local timm-format MAE-Base file to initialise the three encoders "
                                                "('' : from scratch; the paper starts from MAE-Base).")


def _device(config: EgoFormerModelConfig) -> str:
    device = resolve_device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"egoformer_model: device {config.device!r} asked for, but torch sees no CUDA device")
    return str(device)


@dg.asset(
    group_name=EGOFORMER_GROUP, owners=OWNERS, io_manager_key=PRODUCT_IO_MANAGER_KEY, code_version="2",  # 2: the paper's sum fusion and 6D body parametrisation (issue 22)
    kinds={"python", "parquet", "pytorch"}, pool="gpu",
    op_tags=GPU_RESOURCES, retry_policy=HEAVY_RETRY,  # Dask: a worker with --resources GPU=1
    ins={name: dg.AssetIn(name, partition_mapping=_ALL) for name in _UPSTREAM},
    # Retraining is deliberate (UI, `eh annotate`): the model is trained once when it is missing and
    # every clip's products exist, not again on each upstream change (eh_assets/defs/automation.py).
    automation_condition=dg.AutomationCondition.on_missing(),
    check_specs=[dg.AssetCheckSpec(CHECK_LOSS, asset="egoformer_model",
                                   description="The total training loss went down from the first to the last epoch.")],
)
@timed  # start / end lines, stage progress (eh_assets.progress)
def egoformer_model(context: dg.AssetExecutionContext, config: EgoFormerModelConfig,
                    clip_manifest: dict[str, ClipManifest], camera_poses: dict[str, CameraPoses],
                    boxes_2d: dict[str, Boxes2D], poses_2d: dict[str, Poses2D],
                    poses_3d_refined: dict[str, Poses3DRefined], meshes: dict[str, Meshes]):
    """EgoFormer (BEV root, body parameters, 2D pose) trained on every ego RGB box of the train
    clips, targets from poses_3d_refined, meshes and poses_2d (eh_models.annotation_dataset)."""
    device = _device(config)
    train = sorted(c for c, m in clip_manifest.items() if m.split == "train")
    if not train:
        raise ValueError(f"egoformer_model: no clip has split 'train' (clips: {sorted(clip_manifest)})")
    epochs = config.epochs if config.epochs is not None else DEFAULT_EPOCHS.get(config.preset)
    base = preset_config(config.preset, epochs, batch_size=config.batch_size, lr=config.lr,
                         image_height=config.image_height, image_width=config.image_width, seed=config.seed,
                         mae_checkpoint=config.mae_checkpoint or None, fusion=config.fusion)
    model_config = base.replace(num_body_params=body_params_for({c: meshes[c] for c in train}, base.num_body_params))
    dataset = ConcatEgoFormerDataset([
        build_annotation_dataset(Path(clip_manifest[c].root), clip_manifest[c], camera_poses[c], boxes_2d[c],
                                 poses_3d_refined[c], poses_2d[c], meshes[c], model_config)
        for c in train
    ])
    if len(dataset) == 0:
        raise ValueError(f"egoformer_model: the train clips {train} have no visible ego RGB box to learn from")
    ego_dataset = dataset
    if config.pose_photos:
        people = photo_people(config.pose_photos, config.pose_photo_sets)
        dataset = PoseMixDataset(ego_dataset, KeypointPhotoDataset(model_config, people))
    storage = context.resources.product_io_manager.storage.resolved()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # CPU: small ops on shared cores, where more threads cost more than they give
    try:
        product = train_model_product(model_config, dataset, asset_folder(storage, context.asset_key) / "checkpoints",
                                      on_epoch=lambda row: context.log.info(f"epoch {row['epoch']}: {row}"),
                                      device=device)
        fit = evaluate(product.root_estimator(device=device).model, ego_dataset, model_config.batch_size)
    finally:
        torch.set_num_threads(threads)
    dropped, first, last = loss_dropped(product.history)
    final = product.history[-1]
    metadata: dict[str, object] = {
        "samples": product.samples, "train_clips": len(train), "train_clip_keys": ", ".join(train),
        "epochs": len(product.history), "seconds": product.seconds, "parameters": product.parameters,
        **{f"{k}_final": float(final[k]) for k in HISTORY_LOSSES}, "loss_total_first": first,
        "train_bev_acc": float(fit["val_bev_acc"]), "train_root_xz_median_m": float(fit["val_root_xz_median_m"]),
        "body_targets": int(sum(r.body_valid for d in ego_dataset.datasets for r in d.records)),
        "pose_photo_people": len(dataset) - len(ego_dataset),
        "root_height_m": product.root_height_m, "device": product.device, "preset": config.preset,
        "checkpoint": dg.MetadataValue.path(product.checkpoint_path),
        "history": markdown_table(["epoch", "lr", *HISTORY_LOSSES, "seconds"], [
            [row["epoch"], f"{row['lr']:.3g}", *(f"{row[k]:.4f}" for k in HISTORY_LOSSES), f"{row['seconds']:.1f}"]
            for row in product.history]),
    }
    yield dg.Output(product, metadata=metadata)
    # The bar: the last epoch's total loss below the first's (eh_models.model_product.loss_dropped).
    yield bar_check(CHECK_LOSS, Bar("loss_total_last", last, "<=", first), severity=dg.AssetCheckSeverity.WARN,
                    metadata={"loss_total_first": first, "loss_dropped": dropped})
