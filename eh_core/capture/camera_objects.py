"""Thin bridges from the parsed capture records to ``eh_core.cameras`` objects.

The parsers in this package return raw numbers; these helpers only hand them to the camera
models (imported lazily, so reading a capture never needs the camera code).
"""

from __future__ import annotations

from eh_core.capture.aria_calib import STREAMS, AriaFrameCalib
from eh_core.capture.colmap_text import ColmapModel


def aria_posed_cameras(frame_calib: AriaFrameCalib, image_sizes: dict, orientation: str = "sensor") -> dict:
    """stream -> ``PosedCamera`` of the stored images (Fisheye624 model, ``T_cam_world``).

    ``image_sizes``: stream -> (width, height) of that stream's stored images (e.g. from the
    ClipManifest row of the view). ``orientation``: how the capture stores its Aria images
    (``ClipManifest.aria_orientation``): ``"sensor"`` — the calib file's lens and pose as they
    are; ``"upright"`` (the release) — the same lens turned to the upright images
    (``eh_core.cameras.orientation``).
    """
    from eh_core.cameras import AriaFisheye624Camera, PosedCamera
    from eh_core.cameras.orientation import check_orientation, upright_params, upright_T_cam_world

    check_orientation(orientation)
    out = {}
    for stream in STREAMS:
        calib = frame_calib.stream(stream)
        width, height = (int(v) for v in image_sizes[stream])
        params, T = calib.intrinsics, calib.T_cam_world
        if orientation == "upright":
            params, T = upright_params(params, width), upright_T_cam_world(T)
        out[stream] = PosedCamera(AriaFisheye624Camera(params, width, height), T)
    return out


def colmap_posed_camera(model: ColmapModel, image_name: str):
    """The ``PosedCamera`` of one registered image of a COLMAP model (by name, e.g.
    ``cam01/00001.jpg``); the principal point is moved to the project's pixel convention by
    ``camera_from_colmap``."""
    from eh_core.cameras import PosedCamera
    from eh_core.cameras.readers import camera_from_colmap

    image = model.image_by_name(image_name)
    camera = model.cameras[image.camera_id]
    return PosedCamera(camera_from_colmap(camera.model, camera.width, camera.height, camera.params), image.T_cam_world)
