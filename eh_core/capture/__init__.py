"""Reading captures in the EgoHumans layout (see docs/capture-format.md).

Parsers return raw numbers (arrays, small dataclasses); the camera objects are built from
them by ``eh_core.cameras``.
"""

from eh_core.capture.aria_calib import (
    STREAMS,
    AriaCalibSeries,
    AriaFrameCalib,
    AriaStreamCalib,
    read_aria_calib,
    read_aria_calibs,
    write_aria_calib,
)
from eh_core.capture.colmap_text import (
    ColmapCamera,
    ColmapImage,
    ColmapModel,
    ColmapPoint3D,
    from_pycolmap,
    read_colmap_text,
    to_pycolmap,
    write_colmap_text,
)
from eh_core.capture.camera_objects import aria_posed_cameras, colmap_posed_camera
from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.exo import read_exo_intrinsics
from eh_core.capture.images import jpeg_size
from eh_core.capture.layout import discover_captures, is_capture_dir, read_manifest, slugify
from eh_core.capture.manifest import ClipManifest
from eh_core.capture.mps import (
    MPS_CAMERA_LABELS,
    TRAJECTORY_COLUMNS,
    MpsCameraCalib,
    MpsTrajectory,
    make_camera_record,
    make_online_calibration_record,
    online_calibration_cameras,
    read_mps_online_calibration,
    read_mps_trajectory,
    write_mps_online_calibration,
    write_mps_trajectory,
)

__all__ = [
    "STREAMS",
    "MPS_CAMERA_LABELS",
    "TRAJECTORY_COLUMNS",
    "AriaCalibSeries",
    "AriaFrameCalib",
    "AriaStreamCalib",
    "CaptureFormatError",
    "ClipManifest",
    "ColmapCamera",
    "ColmapImage",
    "ColmapModel",
    "ColmapPoint3D",
    "MpsCameraCalib",
    "MpsTrajectory",
    "aria_posed_cameras",
    "colmap_posed_camera",
    "discover_captures",
    "from_pycolmap",
    "is_capture_dir",
    "jpeg_size",
    "make_camera_record",
    "make_online_calibration_record",
    "online_calibration_cameras",
    "read_aria_calib",
    "read_aria_calibs",
    "read_colmap_text",
    "read_exo_intrinsics",
    "read_manifest",
    "read_mps_online_calibration",
    "read_mps_trajectory",
    "slugify",
    "to_pycolmap",
    "write_aria_calib",
    "write_colmap_text",
    "write_mps_online_calibration",
    "write_mps_trajectory",
]
