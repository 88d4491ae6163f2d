"""Top-down 2D pose estimators behind one interface (``PoseEstimator2D``): the simulated
keypoints a capture ships (``estimates/keypoints2d.parquet``, the default) and an ONNX
HRNet / RTMPose network; and the official cleaning rules."""

from eh_core.pose2d.cleaning import CleaningResult, CleaningSettings, clean_poses, pose_oks
from eh_core.pose2d.interface import PoseEstimator2D, empty_keypoints
from eh_core.pose2d.onnx_topdown import (
    COCO_FLIP,
    OnnxTopDownEstimator,
    TopDownSettings,
    crop_affine,
    crop_region,
    decode_heatmaps,
    decode_simcc,
    input_to_image,
)
from eh_core.pose2d.simulated import SimulatedPoseEstimator

__all__ = [
    "COCO_FLIP", "CleaningResult", "CleaningSettings", "OnnxTopDownEstimator", "PoseEstimator2D",
    "SimulatedPoseEstimator", "TopDownSettings", "clean_poses", "crop_affine", "crop_region",
    "decode_heatmaps", "decode_simcc", "empty_keypoints", "input_to_image", "pose_oks",
]
