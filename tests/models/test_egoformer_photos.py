"""Real keypoint photos (../shared/realdata, COCO val2017 and mmpose's test sets) mixed into
EgoFormer's 2D-pose training: samples have pose targets at the labelled joints and no BEV / body
target, the BEV loss ignores them, and a small mixed run trains."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from eh_models.config import tiny_config
from eh_models.dataset import SyntheticEgoFormerDataset, validate_sample
from eh_models.egoformer import EgoFormer
from eh_models.losses import EgoFormerLoss
from eh_models.photo_dataset import KeypointPhotoDataset, PoseMixDataset, photo_people
from eh_models.train import run_model, train_egoformer

torch.set_num_threads(1)
CONFIG = tiny_config(epochs=3)


class _Ego(SyntheticEgoFormerDataset):
    clips = ["synthetic"]
    root_height_m = 0.9

    def fingerprint(self) -> str:
        return "synthetic"


@pytest.fixture(scope="module")
def photos(realdata):
    people = photo_people(realdata, ("coco", "crowdpose", "aic", "posetrack18"))
    return KeypointPhotoDataset(CONFIG, people)


def test_photo_samples_carry_pose_targets_only(photos):
    assert len(photos) == 12 + 4 + 9 + 14  # people with labelled joints, crowd regions left out
    for i in (0, len(photos) - 1):
        s = photos[i]
        validate_sample(s, CONFIG, "photo")
        assert not s["bev_valid"] and not s["body_valid"] and float(s["bev"].abs().sum()) == 0.0
        assert torch.equal(s["left"], torch.zeros_like(s["left"]))
        labelled = photos.people[i].keypoints[:, 2] > 0
        w = s["joint_weights"].numpy().astype(bool)
        assert w.any() and not (w & ~labelled).any()  # weight only where a joint is labelled
        # each weighted joint's heatmap peaks at its (rounded) target pixel
        j = int(np.flatnonzero(w)[0])
        peak = np.unravel_index(int(s["pose"][j].argmax()), s["pose"][j].shape)
        np.testing.assert_allclose(peak[::-1], np.round(s["joints_2d"][j].numpy()), atol=1)


def test_bev_loss_ignores_photo_samples_and_mixed_training_runs(photos, tmp_path):
    ego = _Ego(CONFIG, 32, seed=0)
    mix = PoseMixDataset(ego, photos)
    assert len(mix) == 32 + len(photos) and bool(mix[0]["bev_valid"]) and not bool(mix[len(ego)]["bev_valid"])
    assert mix.clips == ["synthetic"] and mix.fingerprint() != PoseMixDataset(ego, KeypointPhotoDataset(CONFIG, photos.people[:3])).fingerprint()
    torch.manual_seed(0)
    model = EgoFormer(CONFIG)
    batch = torch.utils.data.default_collate([photos[i] for i in range(4)])
    terms = EgoFormerLoss(CONFIG)(run_model(model, batch), batch)
    assert float(terms["bev"].detach()) == 0.0 and float(terms["pose"].detach()) > 0  # photos teach the pose head only
    terms["total"].backward()
    assert model.encoders["rgb"].patch_embed.proj.weight.grad.abs().sum() > 0  # through the crop
    result = train_egoformer(CONFIG, mix, tmp_path)
    assert len(result.history) == 3 and result.history[-1]["loss_pose"] < result.history[0]["loss_pose"]
