"""Camera models and posed cameras (see ``docs/cameras.md``).

All models map ``(..., 3)`` camera-frame points (OpenCV frame) to ``(..., 2)`` pixels with
``project`` and back to ``(..., 3)`` unit rays with ``unproject``; NaN marks points behind the
camera or outside a model's valid field of view. ``PosedCamera`` adds ``T_cam_world``.
"""

from eh_core.cameras.base import CameraModel
from eh_core.cameras.fisheye624 import AriaFisheye624Camera
from eh_core.cameras.models import OpenCVCamera, OpenCVFisheyeCamera, PinholeCamera
from eh_core.cameras.posed import PosedCamera

__all__ = [
    "AriaFisheye624Camera",
    "CameraModel",
    "OpenCVCamera",
    "OpenCVFisheyeCamera",
    "PinholeCamera",
    "PosedCamera",
]
