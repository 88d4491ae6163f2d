"""The continuous 6D rotation representation (Zhou et al., CVPR 2019) that EgoFormer's mesh head
predicts (supplementary: 6D joint rotations, shape, a 6-dim global orientation).

A rotation matrix R (3, 3) is stored as its first two *rows*, ``R[:2].reshape(6)`` (PyTorch3D's
``matrix_to_rotation_6d`` convention); decoding is Gram-Schmidt on the two rows and their cross
product, so any 6-vector with two non-parallel halves maps to a valid rotation.

Shapes: ``...`` any leading batch shape.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation


def matrix_to_6d(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> (..., 6): the first two rows, flattened."""
    R = np.asarray(R, dtype=np.float64)
    return R[..., :2, :].reshape(*R.shape[:-2], 6)


def rotvec_to_6d(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) (axis x angle, radians) -> (..., 6)."""
    rv = np.asarray(rotvec, dtype=np.float64)
    R = Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(*rv.shape[:-1], 3, 3)
    return matrix_to_6d(R)


def matrix_from_6d(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> rotation matrices (..., 3, 3) by Gram-Schmidt (rows b1, b2, b1 x b2)."""
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-2)
