"""Simulated person detector and top-down 2D pose estimator (COCO-17), driven by ground truth.

They stand in for a real detector and HRNet on synthetic captures (``metadata.json`` lists
``detections`` and ``keypoints2d`` under ``simulated``), so the pipeline meets the errors it
would meet on real images, with known rates.

Detector, per view and frame (no identities):
  * a person is detected with probability ``p_detect`` times two logistic ramps: one in the
    visible fraction of the body (mostly occluded people are missed) and one in the visible box
    height (tiny people are missed);
  * the box is the visible (silhouette) box with every edge jittered by a Gaussian of
    ``box_jitter`` times the box's width / height, clipped to the image;
  * scores ~ Beta(2 + 8 q, 2) for true detections (q = visible fraction; mean 0.83 when fully
    visible, 0.5 when hidden) and Beta(2, 5) for false positives;
  * false positives: Poisson(``false_positives_per_image``) boxes of person-like shape;
  * greedy NMS at IoU ``nms_iou`` (cv2.dnn.NMSBoxes), as a real detector's post-processing:
    two people overlapping that much yield one box.

2D pose, per (view, frame, person) with a visible box (the estimator is given that box):
  * joints inside the image and visible: Gaussian noise of sigma ``noise_scale * k_j * s`` per
    axis, ``k_j`` the COCO per-joint OKS constant and ``s = sqrt(box area)``; confidence
    ~ Beta(8, 2);
  * joints inside the image but occluded: sigma times ``occluded_noise_factor``, confidence
    ~ Beta(2, 4);
  * joints outside the image / field of view: a guess near the box edge, confidence
    ~ Beta(1.5, 6);
  * gross outliers (rate ``outlier_rate`` per joint): uniform in the box, confidence
    ~ Beta(3, 4);
  * left/right swaps (rate ``swap_rate`` per person): the whole skeleton's left and right
    joints exchanged;
  * every keypoint lies inside the estimator's crop (the box enlarged by 25 %, as top-down
    networks crop).

Defaults are what a COCO-trained detector and HRNet-W32 plausibly show on people of this size:
``noise_scale`` 0.5 gives an expected per-keypoint OKS of exp(-0.5^2) = 0.78 on visible joints
(HRNet-W32: AP 0.74-0.76 on COCO val); a few per cent outliers and swaps are what the paper's
RANSAC triangulation is there to reject.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from eh_core.capture.estimates import Detections, Keypoints2D
from eh_core.capture.groundtruth import GTBoxes2D, GTJoints2D

from eh_core.skeleton import COCO_FLIP
from eh_core.skeleton import COCO_OKS_K as COCO_SIGMAS  # cocoapi's sigmas, COCO-17 order


@dataclasses.dataclass(frozen=True)
class DetectorParams:
    """Simulated detector (defaults: a COCO-trained detector on 250-500 px images)."""

    p_detect: float = 0.97  # recall on big, unoccluded people
    visible_fraction_mid: float = 0.3  # visible fraction at which recall halves
    visible_fraction_width: float = 0.06  # width of that ramp
    height_mid_px: float = 10.0  # visible box height at which recall halves
    height_width_px: float = 2.0
    box_jitter: float = 0.04  # sigma of each edge, fraction of box width / height
    false_positives_per_image: float = 0.05
    nms_iou: float = 0.7


@dataclasses.dataclass(frozen=True)
class KeypointParams:
    """Simulated top-down 2D pose estimator (defaults: HRNet-W32-like)."""

    noise_scale: float = 0.5  # sigma = noise_scale * COCO k_j * sqrt(box area)
    occluded_noise_factor: float = 2.0
    outlier_rate: float = 0.03  # per joint
    swap_rate: float = 0.02  # per person instance
    crop_padding: float = 1.25  # keypoints stay inside the box enlarged by this


@dataclasses.dataclass(frozen=True)
class DetectionTruth:
    """What the simulator did, for tests (never written): ``gt_row`` (N,) index into the
    GTBoxes2D rows of each detection, -1 for a false positive."""

    gt_row: np.ndarray


@dataclasses.dataclass(frozen=True)
class KeypointTruth:
    """What the simulator did, for tests (never written), rows aligned with Keypoints2D.

    gt_row    (N,) index into GTBoxes2D / GTJoints2D
    sigma_px  (N, 17) noise sigma used per joint (pixels)
    outlier   (N, 17) bool: gross outlier
    swapped   (N,) bool: left/right swapped
    """

    gt_row: np.ndarray
    sigma_px: np.ndarray
    outlier: np.ndarray
    swapped: np.ndarray


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def simulate_detections(
    boxes: GTBoxes2D,
    view_sizes: dict[str, tuple[int, int]],
    frames: list[int],
    rng: np.random.Generator,
    params: DetectorParams = DetectorParams(),
) -> tuple[Detections, DetectionTruth]:
    """Detections for every view in ``view_sizes`` (view -> (width, height)) and frame."""
    seen = np.flatnonzero(boxes.visible_pixels > 0)
    box = boxes.box_visible[seen].astype(np.float64)
    w, h = box[:, 2] - box[:, 0], box[:, 3] - box[:, 1]
    q = np.clip(boxes.visible_fraction[seen].astype(np.float64), 0.0, 1.0)
    p = (
        params.p_detect
        * _sigmoid((q - params.visible_fraction_mid) / params.visible_fraction_width)
        * _sigmoid((h - params.height_mid_px) / params.height_width_px)
    )
    detected = rng.random(len(seen)) < p
    jitter = rng.normal(0.0, params.box_jitter, (len(seen), 4)) * np.stack([w, h, w, h], axis=1)
    scores = rng.beta(2.0 + 8.0 * q, 2.0)
    keep = seen[detected]
    candidates = {
        "view": list(boxes.view[keep]),
        "frame": list(boxes.frame[keep]),
        "box": list((box + jitter)[detected]),
        "score": list(scores[detected]),
        "gt_row": list(keep),
    }
    # False positives: person-like boxes (height 5-50 % of the image, aspect 0.3-0.6).
    views = sorted(view_sizes)
    counts = rng.poisson(params.false_positives_per_image, (len(views), len(frames)))
    for vi, fi in zip(*np.nonzero(counts)):
        width, height = view_sizes[views[vi]]
        for _ in range(counts[vi, fi]):
            bh = height * np.exp(rng.uniform(np.log(0.05), np.log(0.5)))
            bw = bh * rng.uniform(0.3, 0.6)
            x0, y0 = rng.uniform(-0.5, width - 0.5 - bw), rng.uniform(-0.5, height - 0.5 - bh)
            candidates["view"].append(views[vi])
            candidates["frame"].append(frames[fi])
            candidates["box"].append(np.array([x0, y0, x0 + bw, y0 + bh]))
            candidates["score"].append(rng.beta(2.0, 5.0))
            candidates["gt_row"].append(-1)

    view = np.array(candidates["view"], dtype=str)
    frame = np.array(candidates["frame"], dtype=np.int64)
    box_all = np.array(candidates["box"], dtype=np.float64).reshape(-1, 4)
    score = np.array(candidates["score"], dtype=np.float64)
    gt_row = np.array(candidates["gt_row"], dtype=np.int64)
    for v, (width, height) in view_sizes.items():  # clip to each view's image rectangle
        rows = view == v
        box_all[rows, 0::2] = box_all[rows, 0::2].clip(-0.5, width - 0.5)
        box_all[rows, 1::2] = box_all[rows, 1::2].clip(-0.5, height - 0.5)
    ok = (box_all[:, 2] - box_all[:, 0] >= 1.0) & (box_all[:, 3] - box_all[:, 1] >= 1.0)
    kept = _nms_per_image(view, frame, box_all, score, ok, params.nms_iou)
    order = np.lexsort((-score[kept], frame[kept], view[kept]))  # view, frame, descending score
    kept = kept[order]
    detections = Detections(
        view=view[kept],
        frame=frame[kept],
        box=box_all[kept].astype(np.float32),
        score=score[kept].astype(np.float32),
        source="simulated",
        simulated=True,
        parameters=dataclasses.asdict(params),
    )
    return detections, DetectionTruth(gt_row[kept])


def _nms_per_image(view, frame, box, score, ok, iou) -> np.ndarray:
    kept = []
    keys = np.unique(np.stack([view, frame.astype(str)], axis=1), axis=0)
    for v, f in keys:
        rows = np.flatnonzero((view == v) & (frame == int(f)) & ok)
        if rows.size == 0:
            continue
        xywh = np.stack([box[rows, 0], box[rows, 1], box[rows, 2] - box[rows, 0],
                         box[rows, 3] - box[rows, 1]], axis=1)
        picked = cv2.dnn.NMSBoxes(xywh.tolist(), score[rows].tolist(), 0.0, iou)
        kept.extend(rows[np.asarray(picked, dtype=np.int64).reshape(-1)])
    return np.array(sorted(kept), dtype=np.int64)


def simulate_keypoints(
    boxes: GTBoxes2D,
    joints: GTJoints2D,
    rng: np.random.Generator,
    params: KeypointParams = KeypointParams(),
) -> tuple[Keypoints2D, KeypointTruth]:
    """Top-down 2D keypoints for every GT row with a visible box (box given = the visible box)."""
    rows = np.flatnonzero(boxes.visible_pixels > 0)
    n = len(rows)
    box = boxes.box_visible[rows].astype(np.float64)
    x0, y0, x1, y1 = (box[:, i, None] for i in range(4))
    scale = np.sqrt(np.maximum((x1 - x0) * (y1 - y0), 1.0))  # (n, 1)
    gt = joints.joints[rows]  # (n, 17, 2)
    visible = joints.visible[rows]
    in_image = joints.in_image[rows] & np.all(np.isfinite(gt), axis=2)
    occluded = in_image & ~visible
    outside = ~in_image

    sigma = params.noise_scale * COCO_SIGMAS[None, :] * scale
    sigma = np.where(occluded, sigma * params.occluded_noise_factor, sigma)
    noise = rng.normal(0.0, 1.0, (n, 17, 2)) * sigma[..., None]
    # Joints the lens or the image misses: the network guesses near the box, at the truth
    # pulled inside the box when known, else anywhere in the box.
    uniform = rng.random((n, 17, 2))
    anywhere = np.stack([x0 + uniform[..., 0] * (x1 - x0), y0 + uniform[..., 1] * (y1 - y0)], axis=2)
    clamped = np.stack([np.clip(gt[..., 0], x0, x1), np.clip(gt[..., 1], y0, y1)], axis=2)
    guess = np.where(np.isfinite(clamped), clamped, anywhere)
    xy = np.where(outside[..., None], guess, gt) + noise

    outlier = rng.random((n, 17)) < params.outlier_rate
    outlier_xy = np.stack(
        [x0 + rng.random((n, 17)) * (x1 - x0), y0 + rng.random((n, 17)) * (y1 - y0)], axis=2
    )
    xy = np.where(outlier[..., None], outlier_xy, xy)

    conf = np.where(visible, rng.beta(8.0, 2.0, (n, 17)), rng.beta(2.0, 4.0, (n, 17)))
    conf = np.where(outside, rng.beta(1.5, 6.0, (n, 17)), conf)
    conf = np.where(outlier, rng.beta(3.0, 4.0, (n, 17)), conf)

    swapped = rng.random(n) < params.swap_rate
    xy[swapped] = xy[swapped][:, COCO_FLIP]
    conf[swapped] = conf[swapped][:, COCO_FLIP]

    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hw, hh = (x1 - x0) / 2 * params.crop_padding, (y1 - y0) / 2 * params.crop_padding
    xy[..., 0] = np.clip(xy[..., 0], cx - hw, cx + hw)
    xy[..., 1] = np.clip(xy[..., 1], cy - hh, cy + hh)

    keypoints = np.concatenate([xy, conf[..., None]], axis=2).astype(np.float32)
    product = Keypoints2D(
        view=boxes.view[rows],
        frame=boxes.frame[rows],
        box=box.astype(np.float32),
        keypoints=keypoints,
        source="simulated",
        simulated=True,
        parameters=dataclasses.asdict(params),
    )
    return product, KeypointTruth(rows, sigma, outlier, swapped)
