"""What the stages share of COLMAP's files: staged image folders, its log level, and the
keypoints and descriptors of a pycolmap database.

Keypoints are COLMAP pixels (top-left pixel centre at 0.5, 0.5); descriptors are float32 on
COLMAP's uint8 SIFT scale (norm ~512).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Iterable, Mapping
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pycolmap

from eh_core.native_log import capture_native_log


class SfmError(RuntimeError):
    """SfM failed, or could not register images or cameras the caller demanded (named in the message).

    ``result`` holds the reconstruction when there was one (to report its figures), else None.
    """

    def __init__(self, message: str, result: object | None = None) -> None:  # result: sfm.SfmResult
        super().__init__(message)
        self.result = result


@dataclasses.dataclass(frozen=True)
class FrameFeatures:
    """SIFT of one frame: ``keypoints`` (K, 2) COLMAP pixels, ``descriptors`` (K, 128) float32."""

    keypoints: np.ndarray
    descriptors: np.ndarray


def stage_images(images: Mapping[str, Path], stage: Path) -> Path:
    """Links ``stage/<name>`` -> the image file, so COLMAP sees one root with the given names."""
    if stage.exists():
        shutil.rmtree(stage)
    for name, path in images.items():
        path = Path(path).resolve()
        if not path.is_file():
            raise SfmError(f"image {name!r}: file {path} does not exist")
        target = stage / name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(path, target)
    return stage


@contextmanager
def colmap_log(verbose: bool):
    """COLMAP's INFO log on (``verbose``) or off (warnings and errors only) inside the block; what
    glog prints there goes through Python logging and is counted (``eh_core.native_log``)."""
    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if verbose else 1  # glog: 0 INFO, 1 WARNING
    try:
        with capture_native_log():
            yield
    finally:
        pycolmap.logging.minloglevel = previous


def read_features(database: Path, names: Iterable[str], files: Mapping[str, Path] | None = None) -> dict[str, FrameFeatures]:
    """Image name -> FrameFeatures of the named images of a pycolmap ``database`` (in the order
    of ``names``). Raises SfmError naming the image (and its file, from ``files``) that the
    database does not hold: COLMAP could not read it."""
    out = {}
    db = pycolmap.Database.open(str(database))
    try:
        for name in names:
            record = db.read_image_with_name(name)
            if record is None:
                raise SfmError(f"image {name!r}: COLMAP could not read {(files or {}).get(name, name)}")
            keypoints = np.asarray(db.read_keypoints(record.image_id))[:, :2].astype(np.float64)
            desc = np.asarray(db.read_descriptors(record.image_id).data).astype(np.float32)
            out[name] = FrameFeatures(keypoints.reshape(-1, 2), desc.reshape(-1, 128))
    finally:
        db.close()
    return out
