"""Detections simulated from MOTChallenge ground truth, for testing trackers without a detector.

MOT17's detection files are not in the project's real data, so trackers are exercised on the
real ground-truth trajectories, seen through a seeded noisy "detector": box jitter, misses that
grow with occlusion, scores that drop with occlusion, and false positives.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.realdata.mot17 import MotSequence


@dataclasses.dataclass(frozen=True)
class DetectorNoise:
    """How the simulated detector errs. Defaults give roughly a public MOT17 detector's
    quality on pedestrians (recall ~0.8, a few false positives per frame)."""

    jitter: float = 0.05
    """Std of the box centre and of the log width / height, as a fraction of the box size."""
    miss_rate: float = 0.05
    """Chance of missing a fully visible pedestrian."""
    occlusion_miss_rate: float = 0.5
    """Extra miss chance at zero visibility (linear in ``1 - visibility``)."""
    min_visibility: float = 0.1
    """Pedestrians less visible than this are never detected."""
    false_positives_per_frame: float = 2.0
    """Mean of the Poisson number of false boxes per frame."""
    score_std: float = 0.1
    """Std of the score noise around ``0.5 + 0.45 * visibility``."""


def simulate_detections(
    gt: MotSequence, seed: int, image_size: tuple[int, int], noise: DetectorNoise | None = None
) -> MotSequence:
    """Detections (a MOT result sequence, ids -1) made from ground truth ``gt``: the considered
    pedestrians (conf 1, class 1). ``image_size`` (width, height) in pixels bounds the false
    positives. Same seed, same detections."""
    noise = noise or DetectorNoise()
    rng = np.random.default_rng(seed)
    people = gt.select((gt.conf.astype(np.int64) != 0) & (gt.classes == 1) & (gt.visibility >= noise.min_visibility))
    n = people.num_rows
    miss = noise.miss_rate + noise.occlusion_miss_rate * (1.0 - people.visibility)
    kept = rng.random(n) >= miss
    l, t, w, h = people.boxes_ltwh.T
    cu = l + w / 2 + rng.normal(0, noise.jitter, n) * w
    cv = t + h / 2 + rng.normal(0, noise.jitter, n) * h
    w2 = w * np.exp(rng.normal(0, noise.jitter, n))
    h2 = h * np.exp(rng.normal(0, noise.jitter, n))
    true_boxes = np.stack([cu - w2 / 2, cv - h2 / 2, w2, h2], axis=1)[kept]
    true_scores = np.clip(0.5 + 0.45 * people.visibility + rng.normal(0, noise.score_std, n), 0.01, 1.0)[kept]
    true_frames = people.frames[kept]

    last = int(gt.frames.max(initial=0))
    counts = rng.poisson(noise.false_positives_per_frame, last)
    fp_frames = np.repeat(np.arange(1, last + 1), counts)
    m = len(fp_frames)
    sizes = people.boxes_ltwh[rng.integers(0, max(n, 1), m), 2:] if n else np.full((m, 2), 50.0)
    width, height = image_size
    corners = rng.random((m, 2)) * np.maximum(np.array([width, height]) - sizes, 1.0)
    fp_boxes = np.concatenate([corners, sizes], axis=1)
    fp_scores = rng.uniform(0.1, 0.7, m)

    frames = np.concatenate([true_frames, fp_frames])
    order = np.argsort(frames, kind="stable")
    count = len(frames)
    return MotSequence(
        frames=frames[order].astype(np.int64),
        ids=np.full(count, -1, dtype=np.int64),
        boxes_ltwh=np.concatenate([true_boxes, fp_boxes])[order],
        conf=np.concatenate([true_scores, fp_scores])[order],
        classes=np.full(count, -1, dtype=np.int64),
        visibility=np.full(count, np.nan),
    )
