"""EgoFormer (Khirodkar et al., ICCV 2023, sec. 4 and supplementary eqs. 4-6): per detected person,
a BEV heatmap of the 3D root in the wearer's camera frame, body parameters and 2D pose, from the
wearer's RGB and two greyscale cameras.

Stage 1 (encoders). Three ViT encoders of one architecture, one per view (separate weights): RGB,
left, right (greyscale repeated to 3 channels), every image resized to H x W. The cropped instance
(resized to H x W) goes through the RGB encoder (it is an RGB image; sharing saves a fourth ViT).
The box mask (B, 1, H, W) is encoded by a patch embedding (one 1-channel patch x patch conv), so
F_bbox is a token map on the same grid.

Fusion, ``config.fusion``:

* ``"sum"`` (default, the paper's eqs. 4-5): F = F_left + F_rgb + F_right + F_bbox + F_instance,
  each (B, D, h, w) (``config.streams`` picks the summands, for Table 4's input ablation). The BEV
  and mesh heads read F; the 2D pose head reads F_instance alone.
* ``"concat"`` (our earlier variant, kept for the ablation): the mask embedding is added to the RGB
  patch tokens before the encoder, the four token sets (RGB+mask, left, right, instance) are tagged
  with learned view embeddings, concatenated (B, 4N, D) and run through ``fusion_depth``
  transformer blocks; BEV from the fused RGB slice, body from the fused instance slice, pose from
  the instance encoding before fusion.

Stage 2 (decoders): ``config.decoders`` says which of BEV ("bev"), body ("mesh") and 2D pose
("pose") exist; an absent head's output is None.

Shapes: B batch, D width, (h, w) = (H / 16, W / 16), N = h * w.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch
from torch import nn

from eh_models.checkpoint import load_mae_state_dict, read_checkpoint
from eh_models.config import EgoFormerSettings
from eh_models.decoders import BevDecoder, BodyDecoder, PoseDecoder
from eh_models.vit import Block, PatchEmbed, ViTEncoder

VIEWS = ("rgb", "left", "right")


class EgoFormerOutput(NamedTuple):
    bev: torch.Tensor
    """(B, P, Q) BEV heatmap of the root over (log rho, phi) bins."""
    body: torch.Tensor | None
    """(B, K) body parameters (shape, 6D global orientation, 6D joint rotations); None without the mesh head."""
    pose: torch.Tensor | None
    """(B, J, H/4, W/4) 2D pose heatmaps over the crop; None without the pose head."""


class EgoFormer(nn.Module):
    """forward(rgb, left, right, mask, crop) -> EgoFormerOutput.

    rgb, left, right, crop: (B, 3, H, W) normalised images; mask: (B, 1, H, W) in [0, 1], 1 inside the box.
    """

    def __init__(self, config: EgoFormerSettings) -> None:
        super().__init__()
        self.config = config
        c = config
        size = (c.image_height, c.image_width)
        self.encoders = nn.ModuleDict({
            view: ViTEncoder(size, c.patch_size, c.embed_dim, c.depth, c.num_heads, c.mlp_ratio) for view in VIEWS
        })
        self.mask_embed = PatchEmbed(c.patch_size, 1, c.embed_dim)  # E_bbox
        if c.fusion == "concat":
            self.view_embed = nn.Parameter(torch.zeros(4, 1, c.embed_dim))  # rgb, left, right, instance
            nn.init.trunc_normal_(self.view_embed, std=0.02)
            self.fusion = nn.ModuleList(Block(c.embed_dim, c.num_heads, c.mlp_ratio) for _ in range(c.fusion_depth))
            self.fusion_norm = nn.LayerNorm(c.embed_dim, eps=1e-6)
        self.bev_decoder = BevDecoder(c.embed_dim, c.deconv_channels, c.bev_bins_rho, c.bev_bins_phi)
        if "mesh" in c.decoders:
            self.body_decoder = BodyDecoder(c.embed_dim, c.deconv_channels, c.body_hidden, c.num_body_params)
        if "pose" in c.decoders:
            self.pose_decoder = PoseDecoder(c.embed_dim, c.deconv_channels, c.num_joints)
        if c.mae_checkpoint:
            self.load_mae_encoders(c.mae_checkpoint)

    def load_mae_encoders(self, path: str | Path) -> dict:
        """Initialise all three encoders from one timm-format MAE state dict; returns the per-encoder load reports."""
        return {view: load_mae_state_dict(self.encoders[view], path) for view in VIEWS}

    def bbox_features(self, mask: torch.Tensor) -> torch.Tensor:
        """F_bbox: mask (B, 1, H, W) -> (B, D, h, w)."""
        h, w = self.config.grid
        tokens = self.mask_embed(mask)  # (B, N, D)
        return tokens.transpose(1, 2).reshape(tokens.shape[0], -1, h, w)

    def features(self, rgb: torch.Tensor, left: torch.Tensor, right: torch.Tensor, mask: torch.Tensor,
                 crop: torch.Tensor) -> dict[str, torch.Tensor]:
        """``fusion="sum"``: each stream's features and their sum, (B, D, h, w) each, keyed
        ``rgb``, ``left``, ``right``, ``bbox``, ``instance`` (only those in ``config.streams``, plus
        ``instance`` whenever the pose head exists: it reads it) and ``fused``."""
        if self.config.fusion != "sum":
            raise ValueError("EgoFormer.features: per-stream features exist for fusion='sum' only")
        streams = self.config.streams
        feats = {"rgb": self.encoders["rgb"](rgb)}
        if "instance" in streams or "pose" in self.config.decoders:
            feats["instance"] = self.encoders["rgb"](crop)
        if "left" in streams:
            feats["left"] = self.encoders["left"](left)
        if "right" in streams:
            feats["right"] = self.encoders["right"](right)
        if "bbox" in streams:
            feats["bbox"] = self.bbox_features(mask)
        feats["fused"] = sum(feats[s] for s in streams)
        return feats

    def forward(self, rgb: torch.Tensor, left: torch.Tensor, right: torch.Tensor, mask: torch.Tensor,
                crop: torch.Tensor) -> EgoFormerOutput:
        if self.config.fusion == "sum":
            feats = self.features(rgb, left, right, mask, crop)
            scene, body_in, instance = feats["fused"], feats["fused"], feats.get("instance")
        else:
            scene, body_in, instance = self._concat_fusion(rgb, left, right, mask, crop)
        return EgoFormerOutput(
            bev=self.bev_decoder(scene),
            body=self.body_decoder(body_in) if "mesh" in self.config.decoders else None,
            pose=self.pose_decoder(instance) if "pose" in self.config.decoders else None,
        )

    def _concat_fusion(self, rgb, left, right, mask, crop) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(BEV input, body input, pose input), (B, D, h, w) each, of the ``"concat"`` variant."""
        h, w = self.config.grid
        feats = [
            self.encoders["rgb"](rgb, extra_tokens=self.mask_embed(mask)),
            self.encoders["left"](left),
            self.encoders["right"](right),
            self.encoders["rgb"](crop),
        ]  # each (B, D, h, w)
        tokens = torch.cat([f.flatten(2).transpose(1, 2) + self.view_embed[i] for i, f in enumerate(feats)], 1)
        for block in self.fusion:
            tokens = block(tokens)  # (B, 4N, D)
        tokens = self.fusion_norm(tokens)
        n = h * w
        b, _, d = tokens.shape

        def as_map(t: torch.Tensor) -> torch.Tensor:
            return t.transpose(1, 2).reshape(b, d, h, w)

        return as_map(tokens[:, :n]), as_map(tokens[:, 3 * n:]), feats[3]


LEGACY_FUSION = "concat"
"""The fusion of checkpoints written before ``EgoFormerSettings.fusion`` existed (the only one then)."""


def load_checkpoint(path: str | Path):
    """(EgoFormer in eval mode, payload) from a training checkpoint (``checkpoint.save_checkpoint``).
    The MAE path is not re-read. A checkpoint whose config has no ``fusion`` predates the field and
    was trained with the concat fusion."""
    payload = read_checkpoint(path)
    values = dict(payload["config"])
    values.setdefault("fusion", LEGACY_FUSION)
    config = EgoFormerSettings.from_dict(values).replace(mae_checkpoint=None)
    model = EgoFormer(config)
    model.load_state_dict(payload["model"])
    return model.eval(), payload
