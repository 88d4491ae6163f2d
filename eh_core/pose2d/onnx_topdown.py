"""A top-down COCO-17 pose network run with onnxruntime: affine crop, network, decode, back.

Two output layouts (``TopDownSettings.output``; ``"auto"`` picks by the number of outputs):

* ``"heatmap"`` (HRNet, SimpleBaseline): one output ``(1, 17, H/4, W/4)``. Each joint is the
  heatmap's argmax moved a quarter pixel towards the larger neighbour (HRNet's
  ``get_final_preds``), confidence = the peak value.
* ``"simcc"`` (RTMPose): two outputs ``(1, 17, W * r)`` and ``(1, 17, H * r)``, ``r`` =
  ``simcc_split_ratio`` (2.0 in RTMPose). x, y = each vector's argmax bin / r; confidence =
  the mean of the two peaks (mmpose ``get_simcc_maximum``).

Crop: the box is enlarged by ``padding`` (1.25, HRNet / mmpose), widened or heightened to the
network's aspect (192 / 256), and mapped by one affine onto the ``256 x 192`` input
(``cv2.warpAffine``, bilinear). Coordinates follow the project convention (pixel (0, 0) is the
centre of the top-left pixel) in every space: the crop's outer edges map onto the input's
``[-0.5, W - 0.5]``, and a heatmap or SimCC bin covers its share of input pixels, its centre at
``(k + 0.5) * stride - 0.5``. With that convention a horizontal flip is an exact reversal of
every output (no HRNet "shift by one" correction is needed). mmpose places the crop half an
input pixel differently (about 0.6 image px for a 250 px person); networks trained that way
carry that constant offset.

Flip test (optional): the mirrored crop is run too; its output is mirrored back, left / right
channels exchanged (``COCO_FLIP``) and averaged with the first.
Input: RGB, ImageNet mean / std (HRNet and RTMPose exports), float32 NCHW.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np

from eh_core.capture.manifest import ClipManifest
from eh_core.pose2d.interface import estimate_clip
from eh_core.skeleton import COCO_FLIP

IMAGENET_MEAN_RGB = (123.675, 116.28, 103.53)
IMAGENET_STD_RGB = (58.395, 57.12, 57.375)


@dataclasses.dataclass(frozen=True)
class TopDownSettings:
    """Defaults: HRNet-W32 / RTMPose-m COCO 256x192 exports."""

    input_size: tuple[int, int] = (256, 192)  # (height, width)
    padding: float = 1.25  # box enlargement before the crop (HRNet / mmpose)
    output: str = "auto"  # "heatmap", "simcc" or "auto" (2 outputs: simcc, 1: heatmap)
    simcc_split_ratio: float = 2.0  # RTMPose
    flip_test: bool = False
    mean_rgb: tuple[float, float, float] = IMAGENET_MEAN_RGB
    std_rgb: tuple[float, float, float] = IMAGENET_STD_RGB


def crop_region(box: np.ndarray, input_hw: tuple[int, int], padding: float) -> tuple[np.ndarray, np.ndarray]:
    """``[x0, y0, x1, y1]`` -> (centre (2,), size (w, h) (2,)) of the crop: the box enlarged by
    ``padding`` and extended to the network's aspect ``w / h = input_w / input_h``."""
    x0, y0, x1, y1 = (float(v) for v in box)
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    w, h = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    aspect = input_hw[1] / input_hw[0]
    if w > aspect * h:
        h = w / aspect
    else:
        w = h * aspect
    return centre, np.array([w, h]) * padding


def crop_affine(centre: np.ndarray, size: np.ndarray, input_hw: tuple[int, int]) -> np.ndarray:
    """(2, 3) image -> network-input affine: the crop's edges ``centre +- size / 2`` onto the
    input's ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` (axis-aligned, so written directly)."""
    sx, sy = input_hw[1] / size[0], input_hw[0] / size[1]
    left, top = centre - size / 2
    return np.array([[sx, 0.0, -0.5 - left * sx], [0.0, sy, -0.5 - top * sy]])


def input_to_image(points: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """(..., 2) network-input pixels -> image pixels, through the inverse of ``affine``."""
    inverse = cv2.invertAffineTransform(affine)
    return points @ inverse[:, :2].T + inverse[:, 2]


def decode_heatmaps(heatmaps: np.ndarray, input_hw: tuple[int, int]) -> np.ndarray:
    """(K, h, w) heatmaps -> (K, 3) ``x, y, peak`` in network-input pixels (module doc)."""
    k, h, w = heatmaps.shape
    flat = heatmaps.reshape(k, -1)
    idx = np.argmax(flat, axis=1)
    peak = flat[np.arange(k), idx]
    py, px = np.divmod(idx, w)
    x, y = px.astype(np.float64), py.astype(np.float64)
    # quarter-pixel step towards the larger neighbour (HRNet get_final_preds)
    inner_x = (px > 0) & (px < w - 1)
    inner_y = (py > 0) & (py < h - 1)
    rows = np.arange(k)
    dx = np.zeros(k)
    dy = np.zeros(k)
    dx[inner_x] = np.sign(heatmaps[rows[inner_x], py[inner_x], px[inner_x] + 1]
                          - heatmaps[rows[inner_x], py[inner_x], px[inner_x] - 1])
    dy[inner_y] = np.sign(heatmaps[rows[inner_y], py[inner_y] + 1, px[inner_y]]
                          - heatmaps[rows[inner_y], py[inner_y] - 1, px[inner_y]])
    x += 0.25 * dx
    y += 0.25 * dy
    stride_x, stride_y = input_hw[1] / w, input_hw[0] / h
    return np.stack([(x + 0.5) * stride_x - 0.5, (y + 0.5) * stride_y - 0.5, peak], axis=1)


def decode_simcc(simcc_x: np.ndarray, simcc_y: np.ndarray, split_ratio: float) -> np.ndarray:
    """(K, W r), (K, H r) SimCC vectors -> (K, 3) ``x, y, confidence`` in network-input pixels."""
    ix, iy = np.argmax(simcc_x, axis=1), np.argmax(simcc_y, axis=1)
    rows = np.arange(len(ix))
    conf = 0.5 * (simcc_x[rows, ix] + simcc_y[rows, iy])
    return np.stack([(ix + 0.5) / split_ratio - 0.5, (iy + 0.5) / split_ratio - 0.5, conf], axis=1)


class OnnxTopDownEstimator:
    """HRNet- or RTMPose-style ONNX network over the boxes of a clip (``PoseEstimator2D``)."""

    def __init__(self, model_path: str | Path, settings: TopDownSettings | None = None,
                 providers: tuple[str, ...] = ("CPUExecutionProvider",)) -> None:
        import onnxruntime as ort

        self.model_path = Path(model_path)
        self.settings = settings or TopDownSettings()
        if not self.model_path.is_file():
            raise FileNotFoundError(f"{self.model_path}: ONNX pose model not found")
        try:
            self.session = ort.InferenceSession(str(self.model_path), providers=list(providers))
        except Exception as exc:  # onnxruntime raises its own exception types
            raise ValueError(f"{self.model_path}: cannot be loaded as an ONNX model: {exc}") from exc
        self.input_name = self.session.get_inputs()[0].name
        outputs = len(self.session.get_outputs())
        kind = self.settings.output
        if kind == "auto":
            kind = "simcc" if outputs == 2 else "heatmap"
        if kind not in ("heatmap", "simcc") or (kind == "simcc") != (outputs == 2):
            raise ValueError(f"{self.model_path}: {outputs} outputs do not fit output={self.settings.output!r}")
        self.kind = kind
        self.source = f"onnx:{self.model_path.name}"

    def _run(self, crop_bgr: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 crop -> (17, 3) in network-input pixels (flip test if set)."""
        s = self.settings
        rgb = crop_bgr[:, :, ::-1].astype(np.float32)
        blob = ((rgb - np.float32(s.mean_rgb)) / np.float32(s.std_rgb)).transpose(2, 0, 1)[None]
        batch = np.concatenate([blob, blob[..., ::-1]]) if s.flip_test else blob
        outputs = []
        for item in batch:  # one crop at a time: exports often fix the batch size to 1
            outputs.append([np.asarray(o)[0] for o in self.session.run(None, {self.input_name: item[None].copy()})])
        first = outputs[0]
        if s.flip_test:  # mirror the flipped crop's output back and swap left / right
            mirrored = [o[COCO_FLIP][..., ::-1] for o in outputs[1]]
            if self.kind == "simcc":  # only the x vector is mirrored
                mirrored[1] = outputs[1][1][COCO_FLIP]
            first = [(a + b) / 2 for a, b in zip(first, mirrored)]
        if self.kind == "heatmap":
            return decode_heatmaps(first[0], s.input_size)
        return decode_simcc(first[0], first[1], s.simcc_split_ratio)

    def estimate_image(self, image_bgr: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """(H, W, 3) image, (N, 4) boxes -> (N, 17, 3) ``x, y, conf`` in image pixels."""
        s = self.settings
        out = np.zeros((len(boxes), 17, 3))
        for i, box in enumerate(np.asarray(boxes, dtype=np.float64).reshape(-1, 4)):
            centre, size = crop_region(box, s.input_size, s.padding)
            affine = crop_affine(centre, size, s.input_size)
            crop = cv2.warpAffine(image_bgr, affine, (s.input_size[1], s.input_size[0]), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
            joints = self._run(crop)
            out[i, :, :2] = input_to_image(joints[:, :2], affine)
            out[i, :, 2] = joints[:, 2]
        return out

    def estimate(self, manifest: ClipManifest, views: np.ndarray, frames: np.ndarray,
                 boxes: np.ndarray) -> np.ndarray:
        return estimate_clip(self.estimate_image, manifest, views, frames, boxes)
