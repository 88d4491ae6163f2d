"""Detector and 2D-pose outputs stored with a capture: ``estimates/*.parquet``.

A capture may ship the outputs of a person detector and of a top-down 2D pose network (real, or
simulated by ``eh_core.synth.estimators`` for synthetic captures; ``simulated`` says which).
Schemas: docs/capture-format.md, section ``estimates/``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from eh_core.capture.groundtruth import read_product_file, write_product_file
from eh_core.products import Product

DETECTIONS_FILE = "detections.parquet"
KEYPOINTS2D_FILE = "keypoints2d.parquet"


@dataclasses.dataclass(frozen=True)
class Detections(Product):
    """Person boxes, one row per detection (N rows), without identity.

    Columns:
        view   (N,) str      ``cam01`` or ``aria01/rgb`` (any view id of the capture)
        frame  (N,) int      frame index (the ``%05d`` of the image)
        box    (N, 4) f4     ``[x0, y0, x1, y1]`` pixels (pixel (0, 0) = centre of top-left pixel)
        score  (N,) f4       detector confidence in [0, 1]
    Attributes:
        source     what produced them (e.g. ``"simulated"`` or a model name)
        simulated  True when produced by the capture simulator
        parameters the producer's settings (JSON), e.g. the simulator's rates
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    frame: np.ndarray
    box: np.ndarray
    score: np.ndarray
    source: str
    simulated: bool
    parameters: dict


@dataclasses.dataclass(frozen=True)
class Keypoints2D(Product):
    """COCO-17 keypoints from a top-down estimator, one row per input box (N rows).

    Columns:
        view       (N,) str
        frame      (N,) int
        box        (N, 4) f4        the box the estimator was given, ``[x0, y0, x1, y1]``
        keypoints  (N, 17, 3) f4    ``x, y, confidence`` per COCO-17 joint (pixels; conf in [0, 1])
    Attributes:
        source, simulated, parameters   as in Detections
    """

    SCHEMA_VERSION = 1

    view: np.ndarray
    frame: np.ndarray
    box: np.ndarray
    keypoints: np.ndarray
    source: str
    simulated: bool
    parameters: dict


def write_estimates(
    capture_dir: str | os.PathLike[str], detections: Detections, keypoints: Keypoints2D
) -> Path:
    """Write both files into ``capture_dir/estimates/`` (atomic each); returns the folder."""
    folder = Path(capture_dir) / "estimates"
    write_product_file(folder / DETECTIONS_FILE, detections)
    write_product_file(folder / KEYPOINTS2D_FILE, keypoints)
    return folder


def read_detections(capture_dir: str | os.PathLike[str]) -> Detections:
    """``capture_dir/estimates/detections.parquet``; CaptureFormatError naming it when bad."""
    return read_product_file(Path(capture_dir) / "estimates" / DETECTIONS_FILE, Detections)


def read_keypoints2d(capture_dir: str | os.PathLike[str]) -> Keypoints2D:
    """``capture_dir/estimates/keypoints2d.parquet``; CaptureFormatError naming it when bad."""
    return read_product_file(Path(capture_dir) / "estimates" / KEYPOINTS2D_FILE, Keypoints2D)
