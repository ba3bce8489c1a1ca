"""One egocentric camera frame -> both hands' world poses (what the video mode of the node runs).

detect/track 2D + metric local 3D keypoints -> stable left/right -> lift to the camera by the
translation that minimises the reprojection error -> world frame through the camera's pose.
No rclpy: the node passes numpy images, intrinsics and the camera pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.detection.hand_detector import HandDetection, HandKeypointDetector
from dsposer_ros.detection.handedness import HandednessTracker
from dsposer_ros.detection.lift import CameraIntrinsics, LiftedHand, lift_hand
from dsposer_ros.errors import DetectionError


@dataclass(frozen=True)
class ObservedHand:
    side: int  # 0 left, 1 right
    confidence: float  # hand presence x side confidence, in [0, 1]
    lifted: LiftedHand
    detection: HandDetection


class EgocentricHandPipeline:
    def __init__(
        self,
        detector: HandKeypointDetector,
        min_confidence: float = 0.5,
        max_reprojection_px: float = 25.0,
        tracking: bool = True,
    ) -> None:
        self.detector = detector
        self.tracker = HandednessTracker()
        self.min_confidence = min_confidence
        self.max_reprojection_px = max_reprojection_px
        self.tracking = tracking

    def reset(self) -> None:
        self.detector.reset()
        self.tracker.reset()

    def process(
        self,
        image: np.ndarray,
        encoding: str,
        intrinsics: CameraIntrinsics,
        t_world_optical: np.ndarray,
    ) -> tuple[list[ObservedHand], list[str]]:
        """-> at most one hand per side, and the reasons any detection was rejected."""
        find = self.detector.track if self.tracking else self.detector.detect
        detections = find(image, encoding)
        assignments = self.tracker.update_detections(detections)
        best: dict[int, ObservedHand] = {}
        rejected: list[str] = []
        for a in assignments:
            det = detections[a.index]
            confidence = float(det.confidence)
            if confidence < self.min_confidence:
                rejected.append("hand below min_confidence")
                continue
            try:
                lifted = lift_hand(det.keypoints_2d, det.keypoints_3d, intrinsics,
                                   t_world_optical, a.side)  # fmt: skip
            except DetectionError as err:
                rejected.append(f"3D lift failed: {err}")
                continue
            if not np.isfinite(lifted.wrist_position).all() or (
                lifted.reprojection_rms_px > self.max_reprojection_px
            ):
                rejected.append("3D lift does not reproject onto the keypoints")
                continue
            if lifted.translation[2] <= 0:
                rejected.append("3D lift puts the hand behind the camera")
                continue
            hand = ObservedHand(a.side_index, confidence, lifted, det)
            if a.side_index not in best or best[a.side_index].confidence < confidence:
                best[a.side_index] = hand
        return [best[s] for s in sorted(best)], rejected
