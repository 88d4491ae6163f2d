"""Which images of a ``colmap/workplace`` model are Aria frames and which exo frames, as the
official code decides it (``egohumans/lib/datasets/ego_exo_scene.py``,
``EgoExoScene.get_colmap_camera_mapping`` and ``get_camera_name_from_colmap_camera_id``; and
``exo_camera.py`` ``ExoCamera.__init__``, which reads the frame from the file name):

- a COLMAP camera of 1408 x 1408 pixels is an Aria RGB camera (the full Aria RGB resolution);
  every other camera is an exo camera, named by the first path part of an image that uses it;
- beyond the official rule, an image whose first path part is a device name (``ariaNN``) is an
  Aria frame whatever its camera size (our synthetic clips store smaller RGB images);
- the frame is the number of the file name (``cam01/00012.jpg`` -> 12).

Each image gets the name the pipeline uses (``cam01/00012.jpg``, ``aria01/rgb/00012.jpg``).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import PurePosixPath

from eh_core.capture.colmap_text import ColmapModel

ARIA_RGB_SIZE = (1408, 1408)  # official get_colmap_camera_mapping: width == height == 1408
_ARIA = re.compile(r"^aria\d{2,}$")
_DIGITS = re.compile(r"(\d+)")


@dataclasses.dataclass(frozen=True)
class ColmapImageRole:
    """kind ``"ego"`` | ``"exo"`` | ``"unknown"``; group ``cam01`` / ``aria01`` ("" unknown);
    frame (-1 when the name holds no number); name: the pipeline's name of the image."""

    kind: str
    group: str
    frame: int
    name: str


def classify_images(model: ColmapModel) -> dict[int, ColmapImageRole]:
    """image id -> its role. An Aria image whose name names no device is ``unknown`` (the
    official code does not use Aria images of the model either)."""
    out = {}
    for image_id, image in model.images.items():
        camera = model.cameras[image.camera_id]
        parts = PurePosixPath(image.name).parts
        first = parts[0] if len(parts) > 1 else ""
        numbers = _DIGITS.findall(PurePosixPath(image.name).stem)
        frame = int(numbers[-1]) if numbers else -1
        is_aria = (camera.width, camera.height) == ARIA_RGB_SIZE or bool(_ARIA.match(first))
        if is_aria:
            if _ARIA.match(first) and frame >= 0:
                out[image_id] = ColmapImageRole("ego", first, frame, f"{first}/rgb/{frame:05d}.jpg")
            else:
                out[image_id] = ColmapImageRole("unknown", "", frame, image.name)
        elif first:
            out[image_id] = ColmapImageRole("exo", first, frame, image.name)
        else:
            out[image_id] = ColmapImageRole("unknown", "", frame, image.name)
    return out
