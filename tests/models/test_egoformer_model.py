"""EgoFormer modules: ViT encoder, decoders, the full model's shapes and gradients, config validation."""

from __future__ import annotations

import pytest
import torch

from eh_models.config import EgoFormerSettings, paper_config, scaled_milestones, tiny_config
from eh_models.dataset import SyntheticEgoFormerDataset, validate_sample
from eh_models.egoformer import EgoFormer
from eh_models.losses import EgoFormerLoss
from eh_models.vit import ViTEncoder, resize_pos_embed

torch.set_num_threads(1)


def _batch(config, n=3, seed=0):
    ds = SyntheticEgoFormerDataset(config, n, seed=seed)
    return torch.utils.data.default_collate([ds[i] for i in range(n)])


def test_vit_encoder_shapes():
    enc = ViTEncoder((64, 48), patch_size=16, embed_dim=32, depth=1, num_heads=2)
    out = enc(torch.randn(2, 3, 64, 48))
    assert out.shape == (2, 32, 4, 3)
    with pytest.raises(ValueError, match="multiple of patch"):
        enc(torch.randn(2, 3, 60, 48))


def test_resize_pos_embed():
    pe = torch.randn(1, 1 + 14 * 14, 8)
    assert resize_pos_embed(pe, (14, 14)) is pe
    out = resize_pos_embed(pe, (16, 12))
    assert out.shape == (1, 1 + 16 * 12, 8)
    assert torch.equal(out[:, 0], pe[:, 0])  # cls position untouched
    # Bicubic interpolation reproduces a constant field (weights sum to 1): float32, 1e-5.
    const = torch.ones(1, 1 + 16, 4) * 0.7
    assert torch.allclose(resize_pos_embed(const, (6, 3)), torch.full((1, 19, 4), 0.7), atol=1e-5)
    with pytest.raises(ValueError, match="not a square grid"):
        resize_pos_embed(torch.randn(1, 1 + 12, 8), (4, 4))


@pytest.mark.parametrize("fusion", ["sum", "concat"])
def test_egoformer_shapes_and_every_parameter_gets_a_gradient(fusion):
    config = tiny_config(fusion=fusion)
    torch.manual_seed(0)
    model = EgoFormer(config)
    batch = _batch(config)
    out = model(batch["rgb"], batch["left"], batch["right"], batch["mask"], batch["crop"])
    assert out.bev.shape == (3, config.bev_bins_rho, config.bev_bins_phi)
    assert out.body.shape == (3, config.num_body_params)
    assert out.pose.shape == (3, 17, *config.heatmap_size)
    terms = EgoFormerLoss(config)(out, batch)
    assert set(terms) == {"bev", "body", "pose", "total"}
    expected_total = config.weight_bev * terms["bev"] + config.weight_body * terms["body"] + config.weight_pose * terms["pose"]
    assert torch.allclose(terms["total"], expected_total)
    terms["total"].backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    # Every module is used: left/right encoders, mask embedding, fusion and all three decoders.
    assert no_grad == []
    assert model.encoders["left"].patch_embed.proj.weight.grad.abs().sum() > 0
    assert model.mask_embed.proj.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("fusion", ["sum", "concat"])
def test_mask_changes_the_bev_but_not_the_pose(fusion):
    config = tiny_config(fusion=fusion)
    torch.manual_seed(0)
    model = EgoFormer(config).eval()
    b = _batch(config, 2)
    with torch.no_grad():
        a = model(b["rgb"], b["left"], b["right"], b["mask"], b["crop"])
        c = model(b["rgb"], b["left"], b["right"], torch.zeros_like(b["mask"]), b["crop"])
    assert (a.bev - c.bev).abs().max() > 1e-4
    # Pose comes from the crop encoding only (paper: instance features only), so exactly equal.
    assert torch.equal(a.pose, c.pose)


def test_sum_fusion_is_the_sum_of_the_five_streams():
    # The paper's eqs. 4-5: F = F_left + F_rgb + F_right + F_bbox + F_instance; BEV and mesh read F.
    config = tiny_config()
    assert config.fusion == "sum"
    torch.manual_seed(0)
    model = EgoFormer(config).eval()
    b = _batch(config, 2)
    inputs = [b[k] for k in ("rgb", "left", "right", "mask", "crop")]
    with torch.no_grad():
        f = model.features(*inputs)
        assert set(f) == {"rgb", "left", "right", "bbox", "instance", "fused"}
        assert torch.allclose(f["fused"], f["rgb"] + f["left"] + f["right"] + f["bbox"] + f["instance"], atol=1e-6)
        # Zeroing the left image changes F by exactly the change of F_left, nothing else moves.
        g = model.features(inputs[0], torch.zeros_like(inputs[1]), *inputs[2:])
        assert (g["left"] - f["left"]).abs().max() > 1e-3
        assert torch.allclose(g["fused"] - f["fused"], g["left"] - f["left"], atol=1e-5)
        assert all(torch.equal(g[k], f[k]) for k in ("rgb", "right", "bbox", "instance"))
        # The BEV head reads F: feeding it F gives the model's output.
        out = model(*inputs)
        assert torch.allclose(out.bev, model.bev_decoder(f["fused"]), atol=1e-6)
        assert torch.allclose(out.body, model.body_decoder(f["fused"]), atol=1e-6)
        assert torch.allclose(out.pose, model.pose_decoder(f["instance"]), atol=1e-6)
    assert not hasattr(model, "fusion_norm")  # no extra transformer block in the paper's fusion


def test_streams_and_decoders_ablations():
    config = tiny_config(streams=("rgb", "left", "right"), decoders=("bev", "pose"))
    torch.manual_seed(0)
    model = EgoFormer(config).eval()
    b = _batch(config, 2)
    inputs = [b[k] for k in ("rgb", "left", "right", "mask", "crop")]
    with torch.no_grad():
        f = model.features(*inputs)
        assert torch.allclose(f["fused"], f["rgb"] + f["left"] + f["right"], atol=1e-6)
        out = model(*inputs)
    assert out.body is None and out.pose.shape == (2, 17, *config.heatmap_size)
    assert not hasattr(model, "body_decoder")
    terms = EgoFormerLoss(config)(out, b)
    assert float(terms["body"]) == 0.0 and torch.allclose(terms["total"], terms["bev"] + terms["pose"])
    with pytest.raises(ValueError, match="must include 'rgb'"):
        tiny_config(streams=("left", "right"))
    with pytest.raises(ValueError, match="must include 'bev'"):
        tiny_config(decoders=("mesh",))
    with pytest.raises(ValueError, match="unknown fusion"):
        tiny_config(fusion="mean")
    with pytest.raises(ValueError, match="needs fusion='sum'"):
        tiny_config(fusion="concat", streams=("rgb",))


def test_rotation_6d_round_trip():
    import numpy as np
    from scipy.spatial.transform import Rotation

    from eh_models.rotations import matrix_from_6d, rotvec_to_6d

    rv = np.random.default_rng(0).normal(size=(5, 4, 3))
    x = rotvec_to_6d(rv)
    assert x.shape == (5, 4, 6)
    R = matrix_from_6d(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(R, Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(5, 4, 3, 3), atol=1e-12)
    # Any 6-vector decodes to a rotation (Gram-Schmidt).
    M = matrix_from_6d(torch.randn(7, 6, dtype=torch.float64))
    assert torch.allclose(M @ M.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(7, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(M), torch.ones(7, dtype=torch.float64))


def test_synthetic_samples_are_valid_and_deterministic():
    config = tiny_config()
    a, b, other = (SyntheticEgoFormerDataset(config, 4, seed=s) for s in (3, 3, 4))
    for i in range(4):
        validate_sample(a[i], config)
        assert all(torch.equal(a[i][k], b[i][k]) for k in a[i])
    assert not torch.equal(a[0]["rgb"], other[0]["rgb"])
    bad = dict(a[0], bev=torch.zeros(3, 3))
    with pytest.raises(ValueError, match="'bev' has shape"):
        validate_sample(bad, config, source="clip x frame 3")


def test_configs():
    assert scaled_milestones(210) == (170, 200)
    paper = paper_config()
    assert (paper.image_height, paper.image_width, paper.lr, paper.epochs, paper.lr_milestones) == (256, 192, 5e-4, 210, (170, 200))
    assert paper.grid == (16, 12) and paper.heatmap_size == (64, 48)
    tiny = tiny_config(epochs=6)
    assert tiny.lr_milestones == scaled_milestones(6)
    assert EgoFormerSettings.from_dict(tiny.to_dict()) == tiny
    with pytest.raises(ValueError, match="multiple of patch"):
        tiny_config(image_height=60)
    with pytest.raises(ValueError, match="unknown EgoFormerSettings fields"):
        EgoFormerSettings.from_dict({"depht": 3})
