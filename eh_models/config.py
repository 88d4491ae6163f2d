"""EgoFormer configuration: one dataclass, a tiny CPU/CI preset and the paper's GPU preset.

eh_models never imports dagster; the ``egoformer_model`` asset wraps these fields in its own
Dagster ``Config`` later. Defaults are the paper's (Khirodkar et al., ICCV 2023, sec. 4 and
supplementary) unless a docstring says otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


FUSIONS = ("sum", "concat")
STREAMS = ("rgb", "left", "right", "bbox", "instance")
DECODERS = ("bev", "mesh", "pose")


@dataclass(frozen=True)
class EgoFormerSettings:
    """Every knob of the EgoFormer model, losses and training loop."""

    # --- input -----------------------------------------------------------------------------
    image_height: int = 256
    """H: every view (RGB, left, right), the box mask and the crop are resized to H x W (paper: 256x192)."""
    image_width: int = 192
    """W (paper: 192)."""
    # --- ViT encoder (ViT-Base, as the MAE-Base checkpoint) -----------------------------------
    patch_size: int = 16
    """Patch size of the ViT patch embedding (paper: 16)."""
    embed_dim: int = 768
    """Token width D (ViT-Base: 768)."""
    depth: int = 12
    """Transformer blocks per encoder (ViT-Base: 12)."""
    num_heads: int = 12
    """Attention heads (ViT-Base: 12)."""
    mlp_ratio: float = 4.0
    """MLP hidden width / D (ViT: 4)."""
    fusion: str = "sum"
    """How the streams are fused: ``"sum"`` (the paper, supplementary eqs. 4-5: F = F_left + F_rgb +
    F_right + F_bbox + F_instance, each (B, D, h, w)) or ``"concat"`` (our earlier variant: the box
    mask added to the RGB tokens, the four token sets tagged with view embeddings, concatenated and
    run through ``fusion_depth`` transformer blocks; docs/egoformer.md)."""
    fusion_depth: int = 1
    """``fusion="concat"`` only: transformer blocks over the concatenated tokens."""
    streams: tuple[str, ...] = ("rgb", "left", "right", "bbox", "instance")
    """``fusion="sum"``: the features summed into F (Table 4's input ablation drops some). The pose
    head reads F_instance whatever this says; "rgb" is required."""
    decoders: tuple[str, ...] = ("bev", "mesh", "pose")
    """Decoders built and trained (Table 4's decoder ablation drops "mesh" or "pose"); "bev" is required."""
    mae_checkpoint: str | None = None
    """Local path of a timm-format MAE-Base state dict to initialise the encoders; None: from scratch."""
    # --- decoders ----------------------------------------------------------------------------
    deconv_channels: int = 256
    """Channels of the two deconvolution blocks of every decoder (ViTPose simple decoder: 256)."""
    bev_bins_rho: int = 64
    """P: bins of log(rho) (distance from the camera on the ground plane)."""
    bev_bins_phi: int = 48
    """Q: bins of phi (azimuth, angle of the root from the optical axis in the camera x-z plane)."""
    rho_min_m: float = 0.5
    """Nearest root distance the BEV grid covers, metres (people closer than this are clipped)."""
    rho_max_m: float = 20.0
    """Farthest root distance the BEV grid covers, metres."""
    phi_max_rad: float = math.radians(75.0)
    """phi spans [-phi_max, +phi_max]; 75 deg covers the Aria RGB fisheye's ~150 deg horizontal field."""
    bev_sigma_bins: float = 1.5
    """Std of the Gaussian BEV target, in bins."""
    num_body_params: int = 154
    """Body-parameter vector length, the paper's parametrisation: shape + a 6D global orientation +
    a 6D rotation per joint (``eh_models.rotations``); SMPL: 10 + 6 + 23 x 6 = 154. The asset sets
    it from the meshes product (``annotation_dataset.body_vector_size``)."""
    body_hidden: int = 1024
    """Hidden width of the two-layer body-parameter head."""
    num_joints: int = 17
    """2D pose heatmaps: COCO-17."""
    pose_sigma_px: float = 2.0
    """Std of the Gaussian pose-heatmap target, in heatmap pixels (ViTPose / SimpleBaseline: 2)."""
    # --- losses --------------------------------------------------------------------------------
    weight_bev: float = 1.0
    """Weight of the BEV heatmap MSE in the total loss."""
    weight_body: float = 1e-3
    """Weight of the body-parameter L2 (heatmap MSEs are ~1e-3 per pixel; this keeps the terms comparable)."""
    weight_pose: float = 1.0
    """Weight of the 2D pose heatmap MSE."""
    # --- training --------------------------------------------------------------------------------
    lr: float = 5e-4
    """AdamW learning rate (paper: 5e-4)."""
    weight_decay: float = 0.1
    """AdamW weight decay (ViTPose recipe: 0.1)."""
    epochs: int = 210
    """Training epochs (paper: 210)."""
    lr_milestones: tuple[int, ...] = (170, 200)
    """Epochs at which the lr is multiplied by lr_gamma (paper: 170 and 200)."""
    lr_gamma: float = 0.1
    """Step-decay factor (paper: 0.1)."""
    batch_size: int = 64
    """Instances per optimiser step."""
    seed: int = 0
    """Seed of initialisation, data order and synthetic data."""
    num_workers: int = 0
    """DataLoader workers (0: load in the training process)."""

    def __post_init__(self) -> None:
        if self.image_height % self.patch_size or self.image_width % self.patch_size:
            raise ValueError(f"image {self.image_height}x{self.image_width} is not a multiple of patch {self.patch_size}")
        if self.embed_dim % self.num_heads:
            raise ValueError(f"embed_dim {self.embed_dim} is not divisible by num_heads {self.num_heads}")
        if not 0 < self.rho_min_m < self.rho_max_m:
            raise ValueError(f"need 0 < rho_min_m < rho_max_m, got {self.rho_min_m}, {self.rho_max_m}")
        if self.fusion not in FUSIONS:
            raise ValueError(f"unknown fusion {self.fusion!r}; use one of {FUSIONS}")
        if "rgb" not in self.streams or set(self.streams) - set(STREAMS):
            raise ValueError(f"streams {self.streams} must include 'rgb' and be among {STREAMS}")
        if self.fusion == "concat" and set(self.streams) != set(STREAMS):
            raise ValueError("fusion='concat' fuses every stream; the stream ablation needs fusion='sum'")
        if "bev" not in self.decoders or set(self.decoders) - set(DECODERS):
            raise ValueError(f"decoders {self.decoders} must include 'bev' and be among {DECODERS}")
        if any(m > self.epochs for m in self.lr_milestones):
            raise ValueError(f"lr_milestones {self.lr_milestones} beyond epochs {self.epochs}")

    @property
    def grid(self) -> tuple[int, int]:
        """(h, w) token grid of one view: (H / patch, W / patch)."""
        return self.image_height // self.patch_size, self.image_width // self.patch_size

    @property
    def heatmap_size(self) -> tuple[int, int]:
        """(H/4, W/4): two stride-2 deconvolutions upsample the token grid by 4."""
        h, w = self.grid
        return 4 * h, 4 * w

    def replace(self, **changes) -> "EgoFormerSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "EgoFormerSettings":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown EgoFormerSettings fields: {sorted(unknown)}")
        values = dict(values)
        for key in ("lr_milestones", "streams", "decoders"):
            if key in values:
                values[key] = tuple(values[key])
        return cls(**values)


def scaled_milestones(epochs: int) -> tuple[int, int]:
    """The paper's step decay (170 and 200 of 210 epochs) scaled to ``epochs``."""
    return max(1, round(epochs * 170 / 210)), max(1, round(epochs * 200 / 210))


def paper_config(**changes) -> EgoFormerSettings:
    """The paper's GPU recipe: ViT-Base encoders, 256x192 input, AdamW 5e-4, 210 epochs, decay at 170/200."""
    return EgoFormerSettings().replace(**changes) if changes else EgoFormerSettings()


def tiny_config(**changes) -> EgoFormerSettings:
    """A model that trains in seconds on one CPU core: 2 blocks, dim 64, 2 heads, 64x48 input.

    The schedule keeps the paper's shape (decay x0.1 at 170/210 and 200/210 of the epochs).
    """
    epochs = changes.pop("epochs", 12)
    base = EgoFormerSettings(
        image_height=64, image_width=48, embed_dim=64, depth=2, num_heads=2,
        deconv_channels=32, bev_bins_rho=16, bev_bins_phi=12, bev_sigma_bins=1.0,
        num_body_params=10, body_hidden=64, pose_sigma_px=1.0, lr=2e-3, weight_decay=0.01,
        epochs=epochs, lr_milestones=scaled_milestones(epochs), batch_size=32,
    )
    return base.replace(**changes) if changes else base
