"""Video mode of the hand detection node: egocentric Image + CameraInfo + head pose -> hands.

The camera's pose in the headset frame is a parameter (`video.camera_in_head`: x y z qx qy qz qw,
camera body frame x forward, y left, z up); the world pose of the camera comes from the head pose
nearest the image stamp (an image waits until the head stream has passed its stamp:
dsposer_ros/detection/head_pairing.py, through the node). The hand model loads at start; if it is
missing the node keeps serving, reports it on /diagnostics and tries again every 5 s.

Guided search (`video.guided`, off by default): the node also subscribes to the imputed hand
trajectories (/hands/imputed) and uses their mean and variance to skip the palm detector on frames
where both hands are confidently outside the image and to search predicted boxes more finely
(dsposer_ros/detection/pipeline.py: GuidedSearch). /diagnostics reports the mean detection time
per frame (`detection ms per frame`) and the frames the guide skipped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from dsposer_msgs.msg import HandObservation, HandObservations, ImputedHandTrajectory
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from dsposer_ros.detection.lift import CameraIntrinsics, optical_pose_from_body
from dsposer_ros.errors import DsposerError
from dsposer_ros.geometry import checked_unit_quaternion, quat_to_matrix
from dsposer_ros.ros.conversions import hand_observation, imputed_trajectory_to_numpy, stamp_ns
from dsposer_ros.ros.images import compressed_to_numpy, image_to_numpy
from dsposer_ros.ros.inputs import subscribe_input
from dsposer_ros.ros.params import declare, steady_timer
from dsposer_ros.ros.qos import chain_qos, image_qos, sensor_qos

RETRY_MODEL_S = 5.0
# Raw images need socket receive buffers of a few frames (docs/architecture.md, QoS and
# transport); Linux caps what the DDS profile asks for at net.core.rmem_max.
RMEM_MAX_PATH = "/proc/sys/net/core/rmem_max"
WANTED_RMEM_MAX = 4 * 1024 * 1024


class VideoHandSource:
    def __init__(
        self,
        node: Node,
        pair: Callable[[int, Any], None],
        publish: Callable[[HandObservations, int], None],
    ) -> None:
        """`pair(stamp, job)` finds the head pose of an image; the node then calls
        `detect(job, head)`."""
        self.node, self.pair, self.publish = node, pair, publish
        self.diagnostics = node.diagnostics  # type: ignore[attr-defined]
        self.world_frame = node.world_frame  # type: ignore[attr-defined]
        image_topic = declare(node, "video.image_topic", "/camera/image_raw", "Camera images.")
        info_topic = declare(
            node, "video.camera_info_topic", "/camera/camera_info", "Camera intrinsics."
        )
        compressed = declare(
            node, "video.compressed", False, "Subscribe to <image_topic>/compressed instead."
        )
        pose = declare(
            node, "video.camera_in_head", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            "Camera body-frame pose in the headset frame: x y z qx qy qz qw.",
        )  # fmt: skip
        self.min_confidence = declare(
            node, "video.min_confidence", 0.5, "Hands below this presence are not visible.",
            min_value=0.0, max_value=1.0,
        )  # fmt: skip
        self.tracking = declare(node, "video.tracking", True, "Track hands between frames.")
        queue_depth = declare(
            node, "video.queue_depth", 30,
            "Images queued for the detector (keep-last); overflow is counted as lost.",
            min_value=1, max_value=1000,
        )  # fmt: skip
        # The paper drops video hand rotations as too noisy; ours are also in the detector's own
        # hand frame (x wrist -> middle knuckle, z back of the hand), not the mocap skeleton's.
        self.publish_orientation = declare(
            node, "video.publish_orientation", False,
            "Publish the lifted wrist orientation (has_orientation); off: position only, for "
            "the position-only imputation model.",
        )  # fmt: skip
        guided = declare(
            node, "video.guided", False,
            "Guide the hand search by /hands/imputed (skip the palm detector where no hand can be "
            "in view, search predicted boxes finely).",
        )  # fmt: skip
        guided_topic = declare(
            node, "video.guided_topic", "/hands/imputed", "Imputed hand trajectories (guided)."
        )
        n_sigma = declare(
            node, "video.guided_n_sigma", 3.0,
            "Guided: a predicted hand's box covers this many standard deviations.",
            min_value=0.1, max_value=10.0,
        )  # fmt: skip
        max_age = declare(
            node, "video.guided_max_age_s", 0.5,
            "Guided: predictions older than this are not used (whole-frame search).",
            min_value=0.0,
        )  # fmt: skip
        speed = declare(
            node, "video.guided_hand_speed", 1.0,
            "Guided: m/s a hand may move per second of prediction age (variance inflation).",
            min_value=0.0,
        )  # fmt: skip
        regions = declare(
            node, "video.guided_search_regions", False,
            "Guided: also search the predicted box of a hand not found in the last frame "
            "(finds more hands, costs a palm search on such frames).",
        )  # fmt: skip
        self.full_search_interval = declare(
            node, "video.guided_full_search_interval", 10,
            "Guided: search the whole frame at least every this many frames.",
            min_value=1, max_value=1000,
        )  # fmt: skip
        self.t_head_camera = _pose_matrix(np.asarray(pose, float))
        self.intrinsics: CameraIntrinsics | None = None
        self.image_size: tuple[int, int] | None = None
        self.pipeline: Any = None
        self.guide: Any = None
        self._detection_s = 0.0
        self._detection_frames = 0
        if guided:
            from dsposer_ros.detection.pipeline import GuidedSearch

            self.guide = GuidedSearch(
                n_sigma=n_sigma, max_age_s=max_age, hand_speed=speed, search_regions=regions
            )
            self.guided_input = subscribe_input(
                node, ImputedHandTrajectory, guided_topic, self._on_imputed, chain_qos(),
                self.diagnostics,
            )  # fmt: skip
        self._load_model()
        self.info_input = subscribe_input(
            node, CameraInfo, info_topic, self._on_info, sensor_qos(), self.diagnostics,
            sensor=True, drain=True,
        )  # fmt: skip
        # One image queued (live.yaml): the detector works on the newest, those it could not
        # take in time are superseded, counted as such rather than as losses.
        lost = "superseded by a newer image" if queue_depth == 1 else None
        if compressed:
            self.image_input = subscribe_input(
                node, CompressedImage, f"{image_topic}/compressed", self._on_compressed,
                image_qos(queue_depth), self.diagnostics, sensor=True, lost_reason=lost,
            )  # fmt: skip
        else:
            self.image_input = subscribe_input(
                node, Image, image_topic, self._on_image, image_qos(queue_depth),
                self.diagnostics, sensor=True, lost_reason=lost,
            )  # fmt: skip
            _check_receive_buffer(self.diagnostics)

    def _load_model(self) -> None:
        from dsposer_ros.detection.hand_detector import HandKeypointDetector
        from dsposer_ros.detection.pipeline import EgocentricHandPipeline

        try:
            detector = HandKeypointDetector.from_default()
        except DsposerError as err:
            self.diagnostics.error(f"hand keypoint model unavailable: {err}")
            self._retry = steady_timer(self.node, RETRY_MODEL_S, self._retry_model)
            return
        self.pipeline = EgocentricHandPipeline(
            detector, self.min_confidence, tracking=self.tracking,
            full_search_interval=self.full_search_interval,
        )  # fmt: skip
        self.diagnostics.clear_error()

    def _retry_model(self) -> None:
        self._retry.cancel()
        self._load_model()

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            self.intrinsics = CameraIntrinsics.from_camera_info(msg.k, msg.d, msg.distortion_model)
        except DsposerError as err:
            self.intrinsics = None
            self.diagnostics.drop("bad camera_info", str(err))
            return
        self.image_size = (int(msg.width), int(msg.height))

    def _on_imputed(self, msg: ImputedHandTrajectory) -> None:
        if msg.header.frame_id and msg.header.frame_id != self.world_frame:
            self.diagnostics.drop("imputed hands in the wrong frame", msg.header.frame_id)
            return
        try:
            arrays = imputed_trajectory_to_numpy(msg)
            self.guide.update(
                arrays["stamps_ns"], arrays["mean"], arrays["aleatoric"] + arrays["epistemic"]
            )
        except (DsposerError, ValueError) as err:
            self.diagnostics.drop("imputed hands not usable", str(err))

    def _on_image(self, msg: Image) -> None:
        self._handle(msg.header, lambda: image_to_numpy(msg))

    def _on_compressed(self, msg: CompressedImage) -> None:
        self._handle(msg.header, lambda: compressed_to_numpy(msg))

    def _handle(self, header: Any, decode: Callable[[], tuple[np.ndarray, str]]) -> None:
        if self.pipeline is None:
            self.diagnostics.drop("no hand keypoint model")
            return
        if self.intrinsics is None:
            self.diagnostics.drop("no valid camera_info yet")
            return
        self.pair(stamp_ns(header.stamp), (header, decode))

    def detect(self, job: tuple[Any, Callable[[], tuple[np.ndarray, str]]], head: Any) -> None:
        """Detect and publish the hands of one image, seen from `head` (None: no pose near)."""
        header, decode = job
        if head is None:
            self.diagnostics.drop("no head pose near the image stamp")
            return
        stamp = stamp_ns(header.stamp)
        try:
            image, encoding = decode()
            t_world_head = _pose_matrix(np.concatenate(head))
            t_world_optical = optical_pose_from_body(t_world_head @ self.t_head_camera)
            plan = None
            if self.guide is not None:
                size = self.image_size or (int(image.shape[1]), int(image.shape[0]))
                plan = self.guide.plan(stamp, self.intrinsics, t_world_optical, size)
            start = time.perf_counter()
            hands, rejected = self.pipeline.process(
                image, encoding, self.intrinsics, t_world_optical, plan
            )
            self._timed(time.perf_counter() - start)
        except DsposerError as err:
            self.diagnostics.drop("image not usable", str(err))
            return
        if self.pipeline.skipped:
            self.diagnostics.count("guided: palm search skipped")
        for reason in rejected:
            self.diagnostics.count(f"rejected: {reason}")
        out = HandObservations()
        out.header.stamp = header.stamp
        out.header.frame_id = self.world_frame
        seen = {h.side: h for h in hands}
        sides = []
        for side in (0, 1):
            h = seen.get(side)
            if h is None:
                sides.append(
                    hand_observation(False, source=HandObservation.SOURCE_EGOCENTRIC_VIDEO)
                )
                continue
            sides.append(
                hand_observation(
                    True, h.lifted.wrist_position,
                    h.lifted.wrist_quaternion if self.publish_orientation else None,
                    confidence=h.confidence, source=HandObservation.SOURCE_EGOCENTRIC_VIDEO,
                    keypoints=h.lifted.keypoints_world,
                )
            )  # fmt: skip
        out.left, out.right = sides
        self.publish(out, len(seen))

    def _timed(self, seconds: float) -> None:
        self._detection_s += seconds
        self._detection_frames += 1
        self.diagnostics.set_value(
            "detection ms per frame", f"{1e3 * self._detection_s / self._detection_frames:.2f}"
        )


def _pose_matrix(xyz_quat: np.ndarray) -> np.ndarray:
    if xyz_quat.shape != (7,) or not np.isfinite(xyz_quat).all():
        raise DsposerError(f"a pose needs x y z qx qy qz qw, got {xyz_quat}")
    quat, problem = checked_unit_quaternion(xyz_quat[3:])
    if quat is None:
        raise DsposerError(f"a pose needs a unit quaternion: {problem} in {xyz_quat}")
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(quat)
    t[:3, 3] = xyz_quat[:3]
    return t


def _check_receive_buffer(diagnostics: Any) -> None:
    """Warn once where the kernel would cap the profile's socket buffers below what raw images
    need (a frame then overflows the buffer and best effort does not resend it)."""
    try:
        rmem_max = int(Path(RMEM_MAX_PATH).read_text())
    except (OSError, ValueError):
        return
    diagnostics.set_value("net.core.rmem_max", rmem_max)
    if rmem_max < WANTED_RMEM_MAX:
        diagnostics.warn(
            "rmem_max",
            f"net.core.rmem_max is {rmem_max} bytes: raw images larger than about that are lost "
            f"(best effort); raise it to {WANTED_RMEM_MAX} (sysctl -w net.core.rmem_max=...)",
        )
