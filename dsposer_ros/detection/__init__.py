"""Hand detection from egocentric video: keypoints, 3D lift, stable left/right, visibility.

Public API (numpy + onnxruntime + opencv; no rclpy, no torch):
- HandKeypointDetector.from_default() / from_path(dir); .detect(image, encoding), .track(...)
- lift.CameraIntrinsics, lift.lift_hand, lift.solve_translation, lift.undistort_points
- handedness.HandednessTracker
- visibility.is_visible, visibility.project_hand_roi
"""

from dsposer_ros.detection.hand_detector import (
    DetectorConfig,
    HandDetection,
    HandKeypointDetector,
    HandRoi,
)
from dsposer_ros.detection.handedness import HandednessTracker, SideAssignment
from dsposer_ros.detection.image import SUPPORTED_ENCODINGS, to_rgb8
from dsposer_ros.detection.lift import CameraIntrinsics, LiftedHand, lift_hand, solve_translation
from dsposer_ros.detection.visibility import ImageRoi, is_visible, project_hand_roi

__all__ = [
    "SUPPORTED_ENCODINGS",
    "CameraIntrinsics",
    "DetectorConfig",
    "HandDetection",
    "HandKeypointDetector",
    "HandRoi",
    "HandednessTracker",
    "ImageRoi",
    "LiftedHand",
    "SideAssignment",
    "is_visible",
    "lift_hand",
    "project_hand_roi",
    "solve_translation",
    "to_rgb8",
]
