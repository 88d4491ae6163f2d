"""Real keypoint photos mixed into EgoFormer's 2D-pose training (the paper mixes COCO into the
pose head's training and calls it crucial).

:class:`KeypointPhotoDataset` turns labelled people in ordinary photos (COCO-style keypoint files,
e.g. ``../shared/realdata`` through ``eh_core.realdata.keypoint_sets``) into EgoFormer samples with
a *pose* target only: the crop is the person's box enlarged as for the wearer's boxes
(``dataset.crop_windows`` / ``crop_tensor``, the same code), the labelled joints go to heatmap pixels
of the crop. A photo has no SLAM views, no ego camera and no 3D root: ``left`` / ``right`` are zero
tensors (the normalised mean image: no information), ``rgb`` is the whole photo, ``mask`` the box,
and ``bev_valid`` / ``body_valid`` are False so the BEV and body losses ignore the sample
(``losses.bev_loss`` weights by ``bev_valid``). :class:`PoseMixDataset` joins such photos to an
ego dataset, giving the ego samples ``bev_valid = True``.

Shapes: J = 17 joints (COCO-17), (H', W') = (H/4, W/4) heatmap.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from eh_models.config import EgoFormerSettings
from eh_models.dataset import (box_masks, crop_tensor, crop_windows, pose_heatmaps, read_image, to_window,
                               validate_sample, view_tensor)


@dataclass(frozen=True)
class PhotoPerson:
    """One labelled person of one photo."""

    image_path: Path
    box_xyxy: np.ndarray  # (4,) pixels
    keypoints: np.ndarray  # (17, 3) COCO-17 x, y, visibility (0: not labelled)


def photo_people(realdata: str | Path, sets: Sequence[str] = ("coco",), min_keypoints: int = 1) -> list[PhotoPerson]:
    """The labelled, non-crowd people of ``eh_core.realdata.keypoint_sets`` sets (COCO-17 slots)
    with at least ``min_keypoints`` labelled joints."""
    from eh_core.realdata.keypoint_sets import load_keypoint_set

    people = []
    for name in sets:
        kset = load_keypoint_set(Path(realdata), name)
        for ann in kset.coco["annotations"]:
            if ann["iscrowd"] or ann["num_keypoints"] < min_keypoints:
                continue
            x, y, w, h = ann["bbox"]
            people.append(PhotoPerson(kset.image_paths[int(ann["image_id"])], np.array([x, y, x + w, y + h]),
                                      np.asarray(ann["keypoints"], dtype=np.float64).reshape(17, 3)))
    return people


class KeypointPhotoDataset:
    """Map-style ``EgoFormerDataset`` of photo people with pose targets only (module docstring)."""

    def __init__(self, config: EgoFormerSettings, people: Sequence[PhotoPerson]) -> None:
        if config.num_joints != 17:
            raise ValueError(f"photo keypoints are COCO-17; config.num_joints is {config.num_joints}")
        self.config = config
        self.people = list(people)

    def __len__(self) -> int:
        return len(self.people)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < len(self.people):
            raise IndexError(f"index {index} out of range for {len(self.people)} photo people")
        c = self.config
        person = self.people[index]
        image = read_image(person.image_path)
        window = crop_windows(person.box_xyxy[None], c)[0]
        hh, hw = c.heatmap_size
        labelled = person.keypoints[:, 2] > 0
        joints = np.full((17, 2), np.nan)
        joints[labelled] = to_window(person.keypoints[labelled, :2], window, (hw, hh))
        outside = (joints[:, 0] < -0.5) | (joints[:, 0] > hw - 0.5) | (joints[:, 1] < -0.5) | (joints[:, 1] > hh - 0.5)
        joints[outside] = np.nan
        joints_t = torch.from_numpy(joints.astype(np.float32))
        pose, weights = pose_heatmaps(joints_t, (hh, hw), c.pose_sigma_px)
        shape = (3, c.image_height, c.image_width)
        sample = {
            "rgb": view_tensor(image, c), "left": torch.zeros(shape), "right": torch.zeros(shape),
            "mask": box_masks(person.box_xyxy[None], (image.shape[1], image.shape[0]), c)[0],
            "crop": crop_tensor(image, window, c),
            "root_cam": torch.full((3,), float("nan")), "bev_bin": torch.zeros(2),
            "bev": torch.zeros(c.bev_bins_rho, c.bev_bins_phi), "bev_valid": torch.tensor(False),
            "body": torch.zeros(c.num_body_params), "body_valid": torch.tensor(False),
            "joints_2d": joints_t, "pose": pose, "joint_weights": weights,
        }
        validate_sample(sample, c, f"{person.image_path}")
        return sample


class PoseMixDataset(torch.utils.data.Dataset):
    """An ego dataset followed by photo people; every sample gets ``bev_valid`` (True for the ego
    samples, whose BEV target is real even where all-zero: "no root on the grid")."""

    def __init__(self, ego, photos: KeypointPhotoDataset) -> None:
        if ego.config != photos.config:
            raise ValueError("PoseMixDataset: the ego and photo datasets were built with different configs")
        self.ego, self.photos, self.config = ego, photos, ego.config

    def __len__(self) -> int:
        return len(self.ego) + len(self.photos)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if index < len(self.ego):
            return {**self.ego[index], "bev_valid": torch.tensor(True)}
        return self.photos[index - len(self.ego)]

    @property
    def clips(self) -> list[str]:
        return self.ego.clips

    @property
    def root_height_m(self) -> float:
        return self.ego.root_height_m

    def fingerprint(self) -> str:
        """The ego dataset's fingerprint and every photo person's file, box and keypoints."""
        digest = hashlib.sha256(self.ego.fingerprint().encode())
        for p in self.photos.people:
            digest.update(str(p.image_path).encode())
            digest.update(np.ascontiguousarray(np.concatenate([p.box_xyxy, p.keypoints.ravel()])).tobytes())
        return digest.hexdigest()
