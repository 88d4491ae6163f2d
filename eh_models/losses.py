"""EgoFormer losses: MSE on the BEV heatmap, L2 on body parameters, MSE on 2D pose heatmaps, weighted sum.

Shapes: B batch, P x Q BEV bins, K body parameters, J joints, (H', W') = (H/4, W/4).
"""

from __future__ import annotations

import torch
from torch import nn

from eh_models.config import EgoFormerSettings
from eh_models.egoformer import EgoFormerOutput


def bev_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error over (B, P, Q), over the instances with ``valid`` (B,) true (all without it;
    photo samples mixed in for the pose head have no BEV target)."""
    per_instance = ((pred - target) ** 2).mean((-2, -1))
    if valid is None:
        return per_instance.mean()
    w = valid.to(per_instance.dtype)
    return (per_instance * w).sum() / w.sum().clamp_min(1.0)


def body_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor | None = None) -> torch.Tensor:
    """Squared L2 distance per instance, averaged over instances with ``valid`` (B,) true. (B, K) inputs."""
    per_instance = ((pred - target) ** 2).sum(-1)
    if valid is None:
        return per_instance.mean()
    w = valid.to(per_instance.dtype)
    return (per_instance * w).sum() / w.sum().clamp_min(1.0)


def pose_loss(pred: torch.Tensor, target: torch.Tensor, joint_weights: torch.Tensor | None = None) -> torch.Tensor:
    """MSE over (B, J, H', W'), each joint weighted by ``joint_weights`` (B, J) (0: not annotated)."""
    per_joint = ((pred - target) ** 2).mean((-2, -1))  # (B, J)
    if joint_weights is None:
        return per_joint.mean()
    return (per_joint * joint_weights).sum() / joint_weights.numel()


class EgoFormerLoss(nn.Module):
    """forward(output, batch) -> dict with 'bev', 'body', 'pose' and their weighted sum 'total' (scalars;
    0 for a head the model does not have).

    batch holds 'bev' (B, P, Q), 'bev_valid' (B,) (optional), 'body' (B, K), 'body_valid' (B,), 'pose' (B, J, H', W'),
    'joint_weights' (B, J).
    """

    def __init__(self, config: EgoFormerSettings) -> None:
        super().__init__()
        self.weights = {"bev": config.weight_bev, "body": config.weight_body, "pose": config.weight_pose}

    def forward(self, output: EgoFormerOutput, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        zero = output.bev.new_zeros(())  # a head the config leaves out (Table 4's ablation) adds nothing
        terms = {
            "bev": bev_loss(output.bev, batch["bev"], batch.get("bev_valid")),
            "body": zero if output.body is None else body_loss(output.body, batch["body"], batch.get("body_valid")),
            "pose": zero if output.pose is None else pose_loss(output.pose, batch["pose"], batch.get("joint_weights")),
        }
        terms["total"] = sum(self.weights[k] * v for k, v in terms.items())
        return terms
