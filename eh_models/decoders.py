"""EgoFormer stage-2 decoders: each starts with two deconvolution blocks (supplementary eqs. 4-6).

Shapes: B batch, D token width, (h, w) token grid, C deconv channels, P x Q BEV bins,
K body parameters, J joints. Two stride-2 deconvolutions take (h, w) to (4h, 4w) = (H/4, W/4).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class DeconvBlock(nn.Module):
    """ConvTranspose 4x4 stride 2 + BatchNorm + ReLU: (B, C_in, h, w) -> (B, C_out, 2h, 2w)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.deconv = nn.ConvTranspose2d(in_channels, out_channels, kernel_size=4, stride=2, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.deconv(x)))


def _two_deconvs(in_dim: int, channels: int) -> nn.Sequential:
    return nn.Sequential(DeconvBlock(in_dim, channels), DeconvBlock(channels, channels))


class BevDecoder(nn.Module):
    """Fused scene features (B, D, h, w) -> BEV root heatmap (B, P, Q) over log-polar bins.

    The (4h, 4w) image-aligned map is flipped upside down and resampled to (P, Q): the image
    bottom maps to near bins (small rho) and image columns to phi (left to right), the layout of
    people standing on a floor seen by a forward camera. Attention has already mixed the tokens
    globally, so this is an inductive bias, not a limit.
    """

    def __init__(self, in_dim: int, channels: int, bins_rho: int, bins_phi: int) -> None:
        super().__init__()
        self.bins = (bins_rho, bins_phi)
        self.deconvs = _two_deconvs(in_dim, channels)
        self.head = nn.Conv2d(channels, 1, kernel_size=1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        heat = self.head(self.deconvs(features)).flip(-2)  # (B, 1, 4h, 4w)
        if heat.shape[-2:] != self.bins:
            heat = F.interpolate(heat, size=self.bins, mode="bilinear", align_corners=False)
        return heat[:, 0]


class BodyDecoder(nn.Module):
    """Instance features (B, D, h, w) -> body parameters (B, K): two deconvs, average pool, two FC layers."""

    def __init__(self, in_dim: int, channels: int, hidden: int, num_params: int) -> None:
        super().__init__()
        self.deconvs = _two_deconvs(in_dim, channels)
        self.fc1 = nn.Linear(channels, hidden)
        self.fc2 = nn.Linear(hidden, num_params)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = self.deconvs(features).mean((-2, -1))  # (B, C)
        return self.fc2(F.relu(self.fc1(pooled)))


class PoseDecoder(nn.Module):
    """Instance features (B, D, h, w) -> 2D pose heatmaps (B, J, 4h, 4w) (ViTPose's simple decoder)."""

    def __init__(self, in_dim: int, channels: int, num_joints: int) -> None:
        super().__init__()
        self.deconvs = _two_deconvs(in_dim, channels)
        self.head = nn.Conv2d(channels, num_joints, kernel_size=1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.head(self.deconvs(features))
