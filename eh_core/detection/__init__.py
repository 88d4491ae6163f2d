"""Person detectors behind one interface (``PersonDetector``): the simulated detections a
capture ships (``estimates/detections.parquet``, the default) and an ONNX YOLOX detector."""

from eh_core.detection.interface import PersonDetector, detections_for
from eh_core.detection.onnx_yolox import OnnxYoloxDetector, YoloxSettings, letterbox, postprocess
from eh_core.detection.simulated import SimulatedDetector

__all__ = [
    "OnnxYoloxDetector",
    "PersonDetector",
    "SimulatedDetector",
    "YoloxSettings",
    "detections_for",
    "letterbox",
    "postprocess",
]
