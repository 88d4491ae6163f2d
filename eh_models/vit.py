"""A small, readable Vision Transformer encoder (Dosovitskiy et al. 2021), one block per class.

Parameter names follow timm's ``VisionTransformer`` (``patch_embed.proj``, ``cls_token``,
``pos_embed``, ``blocks.N.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}``, ``norm``), so an
MAE-Base state dict loads with little remapping (``eh_models.checkpoint``). Written here rather
than depending on timm: the encoder is ~100 lines and timm would be a large dependency for it.

Shapes: B batch, D embed_dim, N = h * w tokens, (h, w) = (H / patch, W / patch).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class PatchEmbed(nn.Module):
    """Non-overlapping patch x patch convolution: (B, C, H, W) -> (B, N, D)."""

    def __init__(self, patch_size: int, in_chans: int, embed_dim: int) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2] % self.patch_size or x.shape[-1] % self.patch_size:
            raise ValueError(f"image {tuple(x.shape[-2:])} is not a multiple of patch {self.patch_size}")
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """Multi-head self-attention: (B, N, D) -> (B, N, D), one fused qkv projection as in timm."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # (B, heads, N, D / heads)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    """Two linear layers with GELU: (B, N, D) -> (B, N, D)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block: x + MHSA(LN(x)), then x + MLP(LN(x)). (B, N, D) -> (B, N, D)."""

    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def resize_pos_embed(pos_embed: torch.Tensor, new_grid: tuple[int, int],
                     old_grid: tuple[int, int] | None = None, num_prefix: int = 1) -> torch.Tensor:
    """Bicubic resampling of a ViT position embedding to another token grid.

    pos_embed: (1, num_prefix + h0 * w0, D); the prefix (cls) tokens are kept as they are.
    old_grid: (h0, w0); None: square, sqrt(h0 * w0) (MAE-Base: 224 / 16 = 14 x 14).
    Returns (1, num_prefix + h * w, D).
    """
    prefix, grid_tokens = pos_embed[:, :num_prefix], pos_embed[:, num_prefix:]
    n0 = grid_tokens.shape[1]
    if old_grid is None:
        side = math.isqrt(n0)
        if side * side != n0:
            raise ValueError(f"pos_embed has {n0} grid tokens, not a square grid; pass old_grid")
        old_grid = (side, side)
    if old_grid[0] * old_grid[1] != n0:
        raise ValueError(f"pos_embed has {n0} grid tokens, old_grid {old_grid} has {old_grid[0] * old_grid[1]}")
    if tuple(old_grid) == tuple(new_grid):
        return pos_embed
    d = grid_tokens.shape[-1]
    img = grid_tokens.reshape(1, old_grid[0], old_grid[1], d).permute(0, 3, 1, 2).float()
    img = F.interpolate(img, size=new_grid, mode="bicubic", align_corners=False)
    grid_tokens = img.permute(0, 2, 3, 1).reshape(1, new_grid[0] * new_grid[1], d).to(pos_embed.dtype)
    return torch.cat([prefix, grid_tokens], dim=1)


class ViTEncoder(nn.Module):
    """Patch embedding + cls token + learned position embedding + transformer blocks + LayerNorm.

    forward: images (B, 3, H, W) -> feature map (B, D, h, w) (the cls token is dropped; it is kept
    as a parameter so MAE checkpoints load). ``extra_tokens`` (B, N, D), when given, is added to the
    patch tokens before the blocks (used for the box-mask encoding).
    """

    def __init__(self, image_size: tuple[int, int], patch_size: int = 16, embed_dim: int = 768,
                 depth: int = 12, num_heads: int = 12, mlp_ratio: float = 4.0, in_chans: int = 3) -> None:
        super().__init__()
        self.grid = (image_size[0] // patch_size, image_size[1] // patch_size)
        self.patch_embed = PatchEmbed(patch_size, in_chans, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + self.grid[0] * self.grid[1], embed_dim))
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)
        self._init_weights()

    def _init_weights(self) -> None:
        # timm's / MAE's scheme: truncated-normal tokens, xavier linears, LayerNorm (1, 0).
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.trunc_normal_(self.cls_token, std=0.02)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        w = self.patch_embed.proj.weight
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))

    def forward(self, images: torch.Tensor, extra_tokens: torch.Tensor | None = None) -> torch.Tensor:
        tokens = self.patch_embed(images)  # (B, N, D)
        if tokens.shape[1] != self.grid[0] * self.grid[1]:
            raise ValueError(f"expected images of grid {self.grid} patches, got {tuple(images.shape[-2:])}")
        if extra_tokens is not None:
            tokens = tokens + extra_tokens
        cls = self.cls_token.expand(tokens.shape[0], -1, -1)
        x = torch.cat([cls, tokens], dim=1) + self.pos_embed
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)[:, 1:]  # (B, N, D)
        b, n, d = x.shape
        return x.transpose(1, 2).reshape(b, d, self.grid[0], self.grid[1])
