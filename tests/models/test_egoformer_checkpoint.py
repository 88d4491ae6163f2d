"""MAE (timm-format) state-dict loading into the ViT encoders, and training checkpoint round trips."""

from __future__ import annotations

import torch
import pytest

from eh_models.checkpoint import load_mae_state_dict, read_checkpoint, save_checkpoint
from eh_models.egoformer import load_checkpoint
from eh_models.config import tiny_config
from eh_models.egoformer import EgoFormer
from eh_models.vit import ViTEncoder, resize_pos_embed

torch.set_num_threads(1)


def _write_mae_like(path, grid_side=4, extra=None, drop=()):
    """A fresh tiny ViT saved the way MAE releases weights: timm key names, nested under
    'model', with the MAE decoder and a classifier head that the encoder must ignore."""
    torch.manual_seed(7)
    src = ViTEncoder((16 * grid_side, 16 * grid_side), patch_size=16, embed_dim=64, depth=2, num_heads=2)
    state = {k: v.clone() for k, v in src.state_dict().items() if k not in drop}
    state["mask_token"] = torch.zeros(1, 1, 32)
    state["decoder_embed.weight"] = torch.randn(32, 64)
    state["decoder_blocks.0.attn.qkv.weight"] = torch.randn(96, 32)
    state["head.weight"] = torch.randn(10, 64)
    state.update(extra or {})
    torch.save({"model": state, "epoch": 799}, path)
    return src


def test_mae_state_dict_loads_with_pos_embed_resampled(tmp_path):
    path = tmp_path / "mae_tiny.pth"
    src = _write_mae_like(path)  # 4 x 4 grid, as MAE's 14 x 14 is square
    torch.manual_seed(0)
    dst = ViTEncoder((64, 48), patch_size=16, embed_dim=64, depth=2, num_heads=2)  # 4 x 3 grid
    report = load_mae_state_dict(dst, path)
    assert report.missing == [] and report.unexpected == [] and report.mismatched == []
    assert set(report.ignored) == {"mask_token", "decoder_embed.weight", "decoder_blocks.0.attn.qkv.weight", "head.weight"}
    for key in ("patch_embed.proj.weight", "blocks.1.attn.qkv.weight", "blocks.0.mlp.fc2.bias", "norm.weight", "cls_token"):
        assert torch.equal(dst.state_dict()[key], src.state_dict()[key]), key
    assert torch.equal(dst.pos_embed, resize_pos_embed(src.pos_embed, (4, 3)))
    # On the checkpoint's own grid nothing is resampled: the loaded encoder is the source.
    same = ViTEncoder((64, 64), patch_size=16, embed_dim=64, depth=2, num_heads=2)
    load_mae_state_dict(same, path)
    x = torch.randn(1, 3, 64, 64)
    assert torch.allclose(same(x), src(x), atol=1e-6)  # identical weights; float32 op order only


def test_mae_report_lists_missing_unexpected_and_mismatched(tmp_path):
    path = tmp_path / "partial.pth"
    _write_mae_like(path, extra={"blocks.0.ls1.gamma": torch.ones(64), "blocks.1.norm1.weight": torch.ones(32)},
                    drop=("norm.bias",))
    dst = ViTEncoder((64, 48), patch_size=16, embed_dim=64, depth=2, num_heads=2)
    before = dst.norm.bias.clone()
    report = load_mae_state_dict(dst, path)
    assert report.missing == ["norm.bias"]
    assert report.unexpected == ["blocks.0.ls1.gamma"]
    assert report.mismatched == ["blocks.1.norm1.weight: file (32,) vs model (64,)"]
    assert torch.equal(dst.norm.bias, before)


def test_mae_bad_files(tmp_path):
    dst = ViTEncoder((64, 48), patch_size=16, embed_dim=64, depth=1, num_heads=2)
    with pytest.raises(FileNotFoundError, match="nope.pth"):
        load_mae_state_dict(dst, tmp_path / "nope.pth")
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pth"):
        load_mae_state_dict(dst, junk)
    other = tmp_path / "resnet.pth"
    torch.save({"conv1.weight": torch.zeros(3)}, other)
    with pytest.raises(ValueError, match="no key matches"):
        load_mae_state_dict(dst, other)


def test_egoformer_initialises_all_three_encoders_from_mae(tmp_path):
    path = tmp_path / "mae_tiny.pth"
    src = _write_mae_like(path)
    model = EgoFormer(tiny_config(mae_checkpoint=str(path)))
    for view in ("rgb", "left", "right"):
        assert torch.equal(model.encoders[view].blocks[0].attn.qkv.weight, src.blocks[0].attn.qkv.weight)


def test_training_checkpoint_round_trip(tmp_path):
    config = tiny_config()
    torch.manual_seed(1)
    model = EgoFormer(config).eval()
    path = save_checkpoint(tmp_path / "ck" / "last.pt", model, config, epoch=3, history=[{"epoch": 3, "loss_total": 0.5}])
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]  # no temp file left behind
    loaded, payload = load_checkpoint(path)
    assert payload["epoch"] == 3 and payload["history"][0]["loss_total"] == 0.5
    x = [torch.randn(2, 3, 64, 48) for _ in range(3)] + [torch.rand(2, 1, 64, 48), torch.randn(2, 3, 64, 48)]
    with torch.no_grad():
        a, b = model(*x), loaded(*x)
    assert all(torch.equal(u, v) for u, v in zip(a, b))  # same weights, same ops: bit-identical
    bogus = tmp_path / "bogus.pt"
    torch.save({"model": {}}, bogus)
    with pytest.raises(ValueError, match="bogus.pt: not an EgoFormer training checkpoint"):
        read_checkpoint(bogus)


@pytest.mark.parametrize("fusion", ["sum", "concat"])
def test_checkpoint_records_the_fusion(tmp_path, fusion):
    config = tiny_config(fusion=fusion)
    torch.manual_seed(2)
    model = EgoFormer(config).eval()
    path = save_checkpoint(tmp_path / "last.pt", model, config, epoch=1)
    assert read_checkpoint(path)["config"]["fusion"] == fusion
    loaded, _ = load_checkpoint(path)
    assert loaded.config.fusion == fusion


def test_checkpoint_without_fusion_field_loads_as_concat(tmp_path):
    # Checkpoints written before the field existed were trained with the concat fusion.
    config = tiny_config(fusion="concat")
    torch.manual_seed(3)
    model = EgoFormer(config).eval()
    path = save_checkpoint(tmp_path / "old.pt", model, config, epoch=1)
    payload = read_checkpoint(path)
    for key in ("fusion", "streams", "decoders"):
        del payload["config"][key]
    torch.save(payload, path)
    loaded, _ = load_checkpoint(path)
    assert loaded.config.fusion == "concat"
    x = [torch.randn(2, 3, 64, 48) for _ in range(3)] + [torch.rand(2, 1, 64, 48), torch.randn(2, 3, 64, 48)]
    with torch.no_grad():
        assert torch.equal(model(*x).bev, loaded(*x).bev)
