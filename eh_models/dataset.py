"""EgoFormer samples: the format every dataset yields, and a synthetic dataset with learnable targets.

One sample is one detected person in one ego RGB frame, a dict of tensors:

inputs
    ``rgb``, ``left``, ``right``: (3, H, W) float32, ImageNet-normalised; left/right greyscale repeated to 3 channels.
    ``mask``: (1, H, W) float32, 1 inside the person's box in the RGB image, else 0.
    ``crop``: (3, H, W) float32, the box cropped from the RGB image and resized to H x W, normalised.
targets
    ``root_cam``: (3,) float32, 3D root in the RGB camera frame (metres, OpenCV); NaN if unknown.
    ``bev_bin``: (2,) float32, continuous (p, q) log-polar bin of the root (``eh_models.bev``).
    ``bev``: (P, Q) float32 Gaussian BEV target (all zeros where the root is unknown or off the grid).
    ``body``: (K,) float32 body parameters; ``body_valid``: () bool, False where no mesh fit exists.
    ``joints_2d``: (J, 2) float32, COCO-17 (x, y) in heatmap pixels of the crop (H/4, W/4); NaN if missing.
    ``pose``: (J, H/4, W/4) float32 Gaussian heatmaps; ``joint_weights``: (J,) float32, 0 for missing joints.

The dataset built from annotation products (poses_3d_refined, meshes, poses_2d) implements
``EgoFormerDataset`` later; ``SyntheticEgoFormerDataset`` is for tests and benchmarks.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

from eh_models.bev import BevGrid
from eh_models.config import EgoFormerConfig

INPUT_KEYS = ("rgb", "left", "right", "mask", "crop")
TARGET_KEYS = ("root_cam", "bev_bin", "bev", "body", "body_valid", "joints_2d", "pose", "joint_weights")


@runtime_checkable
class EgoFormerDataset(Protocol):
    """A map-style dataset of EgoFormer samples (the dict described in this module's docstring)."""

    config: EgoFormerConfig

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]: ...


def expected_shapes(config: EgoFormerConfig) -> dict[str, tuple[int, ...]]:
    """Shape of every sample key for ``config``."""
    h, w = config.image_height, config.image_width
    hh, hw = config.heatmap_size
    j = config.num_joints
    return {
        "rgb": (3, h, w), "left": (3, h, w), "right": (3, h, w), "mask": (1, h, w), "crop": (3, h, w),
        "root_cam": (3,), "bev_bin": (2,), "bev": (config.bev_bins_rho, config.bev_bins_phi),
        "body": (config.num_body_params,), "body_valid": (), "joints_2d": (j, 2), "pose": (j, hh, hw),
        "joint_weights": (j,),
    }


def validate_sample(sample: dict[str, torch.Tensor], config: EgoFormerConfig, source: str = "sample") -> None:
    """Raise ValueError naming ``source`` and the key if a sample misses a key or has a wrong shape."""
    for key, shape in expected_shapes(config).items():
        if key not in sample:
            raise ValueError(f"{source}: missing key {key!r}")
        if tuple(sample[key].shape) != shape:
            raise ValueError(f"{source}: {key!r} has shape {tuple(sample[key].shape)}, expected {shape}")


def pose_heatmaps(joints: torch.Tensor, size: tuple[int, int], sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Joints (J, 2) (x, y) heatmap pixels -> heatmaps (J, h, w) with peak 1, weights (J,) (0 where NaN)."""
    ys = torch.arange(size[0], dtype=torch.float32).view(1, -1, 1)
    xs = torch.arange(size[1], dtype=torch.float32).view(1, 1, -1)
    valid = torch.isfinite(joints).all(-1)
    j = torch.nan_to_num(joints, nan=-1e4)
    d2 = (xs - j[:, 0].view(-1, 1, 1)) ** 2 + (ys - j[:, 1].view(-1, 1, 1)) ** 2
    heat = torch.exp(-d2 / (2 * sigma * sigma)) * valid.view(-1, 1, 1)
    return heat, valid.to(torch.float32)


class SyntheticEgoFormerDataset:
    """Seeded synthetic samples whose targets are a learnable function of the images.

    A bright blob in the RGB view marks the person: its column sets the phi bin, its row the rho
    bin (bottom of the image = near, as for people on a floor), its radius shrinks with distance;
    left/right show it greyscale with a distance-dependent shift; the mask is its box. The crop's
    background colour determines the body parameters (a fixed linear map) and 17 dots drawn in it
    are the 2D joints. Sample i depends only on (seed, i).
    """

    def __init__(self, config: EgoFormerConfig, num_samples: int, seed: int = 0) -> None:
        self.config = config
        self.grid = BevGrid.from_config(config)
        self.num_samples = int(num_samples)
        self.seed = int(seed)
        # The body map and the joint template are fixed per dataset family (seed-independent) so a
        # test split with another seed shares the function the model learned.
        fixed = np.random.default_rng(12345)
        self._body_map = fixed.normal(size=(config.num_body_params, 3)).astype(np.float32)
        self._joint_template = fixed.uniform(-1.0, 1.0, size=(config.num_joints, 2)).astype(np.float32)
        self._cache = [self._make(i) for i in range(self.num_samples)]

    def __len__(self) -> int:
        return self.num_samples

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index {index} out of range for {self.num_samples} synthetic samples")
        return self._cache[index]

    def _make(self, index: int) -> dict[str, torch.Tensor]:
        c = self.config
        rng = np.random.default_rng([self.seed, index])
        h, w = c.image_height, c.image_width
        P, Q = c.bev_bins_rho, c.bev_bins_phi
        p, q = rng.uniform(0, P - 1), rng.uniform(0, Q - 1)
        bins = torch.tensor([[p, q]], dtype=torch.float32)
        root = self.grid.bin_to_root(bins, y=0.7)[0]  # camera ~1.6 m up, pelvis ~0.9 m: y = 0.7 m below
        # Image position: column from phi bin, row from rho bin (near = bottom).
        u = (q + 0.5) / Q * w - 0.5
        v = (h - 1) - ((p + 0.5) / P * h - 0.5)
        radius = max(1.5, 0.09 * h * (1.0 - 0.6 * p / P))
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)

        def blob(cu: float) -> np.ndarray:
            return np.exp(-((xx - cu) ** 2 + (yy - v) ** 2) / (2 * radius**2))

        noise = lambda: rng.normal(0, 0.2, size=(h, w)).astype(np.float32)  # noqa: E731
        colour = rng.uniform(-1, 1, size=3).astype(np.float32)
        rgb = np.stack([noise() + 2.0 * blob(u) * (1 + 0.3 * colour[k]) for k in range(3)])
        disparity = 0.05 * w / float(root[2])
        left = np.repeat((noise() + 2.0 * blob(u + disparity))[None], 3, 0)
        right = np.repeat((noise() + 2.0 * blob(u - disparity))[None], 3, 0)
        mask = ((np.abs(xx - u) <= 1.5 * radius) & (np.abs(yy - v) <= 1.5 * radius)).astype(np.float32)[None]
        # Crop: background colour -> body parameters; dots -> joints.
        hh, hw = c.heatmap_size
        centre = np.array([hw / 2, hh / 2]) + rng.uniform(-0.15, 0.15, size=2) * np.array([hw, hh])
        scale = rng.uniform(0.25, 0.35) * np.array([hw, hh])
        joints = (centre + self._joint_template * scale).astype(np.float32)  # (J, 2) heatmap pixels
        crop = colour[:, None, None] * np.ones((3, h, w), np.float32) + 0.1 * rng.normal(size=(3, h, w)).astype(np.float32)
        sx, sy = w / hw, h / hh
        for jx, jy in joints:
            cx, cy = (jx + 0.5) * sx - 0.5, (jy + 0.5) * sy - 0.5
            crop += 2.0 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * (0.6 * sx) ** 2))[None]
        joints_t = torch.from_numpy(joints)
        pose, weights = pose_heatmaps(joints_t, (hh, hw), c.pose_sigma_px)
        return {
            "rgb": torch.from_numpy(rgb.astype(np.float32)),
            "left": torch.from_numpy(left.astype(np.float32)),
            "right": torch.from_numpy(right.astype(np.float32)),
            "mask": torch.from_numpy(mask),
            "crop": torch.from_numpy(crop),
            "root_cam": root.to(torch.float32),
            "bev_bin": bins[0],
            "bev": self.grid.heatmap(bins, c.bev_sigma_bins)[0],
            "body": torch.from_numpy(self._body_map @ colour),
            "body_valid": torch.tensor(True),
            "joints_2d": joints_t,
            "pose": pose,
            "joint_weights": weights,
        }
