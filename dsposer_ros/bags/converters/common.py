"""What every converted bag holds, written from numpy arrays in REP 103.

Topics (frame ``world``; stamps BASE_STAMP_NS + frame / fps unless the source has its own):
  /hmd/pose            geometry_msgs/PoseStamped  headset pose (x forward, y left, z up)
  /tf                  tf2_msgs/TFMessage         world -> head (child frame "head")
  /hmd/imu             sensor_msgs/Imu            where the source has one, or synthesised
  /camera/camera_info  sensor_msgs/CameraInfo     where the source has intrinsics
  /ground_truth/hands  dsposer_msgs/HandObservations  both hands every frame, SOURCE_GROUND_TRUTH
  /hands/device        dsposer_msgs/HandObservations  simulated FoV visibility, SOURCE_SIMULATED_FOV
  /ground_truth/body   dsposer_msgs/BodyPose      ground-truth joints
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np
from tqdm import tqdm

from dsposer_ros import skeleton
from dsposer_ros.bags import messages as m
from dsposer_ros.bags.io import BagWriter
from dsposer_ros.geometry import matrix_to_axis_angle, quat_to_matrix
from dsposer_ros.signals.visibility import FovConfig, hands_visible

WORLD: Final = "world"
HEAD_FRAME: Final = "head"
CAMERA_FRAME: Final = "camera"
GRAVITY: Final = 9.80665  # m/s^2

TOPIC_HMD_POSE: Final = "/hmd/pose"
TOPIC_TF: Final = "/tf"
TOPIC_IMU: Final = "/hmd/imu"
TOPIC_CAMERA_INFO: Final = "/camera/camera_info"
TOPIC_GT_HANDS: Final = "/ground_truth/hands"
TOPIC_DEVICE_HANDS: Final = "/hands/device"
TOPIC_GT_BODY: Final = "/ground_truth/body"


@dataclass
class MotionTrack:
    """Per-frame data of one take, REP 103, metres. F frames at ``fps``.

    head_position (F, 3), head_quat (F, 4) xyzw: the headset pose (x forward).
    wrist_position (F, 2, 3); wrist_quat (F, 2, 4) or None when unknown; wrist_valid (F, 2) bool
    (False where the source has no annotation: the hand is then not visible on either topic).
    hand_keypoints (F, 2, 21, 3) or None, NaN where unknown.
    body_position (F, J, 3), body_quat (F, J, 4) or None, body_joint_names (J,), body_valid (F, J)
    bool or None: invalid joints are left out of that frame's BodyPose (none valid: no message).
    stamps_ns (F,) int64 or None (then BASE_STAMP_NS + frame / fps).
    """

    fps: float
    head_position: np.ndarray
    head_quat: np.ndarray
    wrist_position: np.ndarray
    wrist_quat: np.ndarray | None = None
    wrist_valid: np.ndarray | None = None
    hand_keypoints: np.ndarray | None = None
    body_position: np.ndarray | None = None
    body_quat: np.ndarray | None = None
    body_valid: np.ndarray | None = None
    body_joint_names: Sequence[str] = skeleton.JOINT_NAMES
    body_skeleton: str = skeleton.SKELETON_NAME
    stamps_ns: np.ndarray | None = None
    description: dict[str, str] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.head_position.shape[0])

    def stamps(self) -> np.ndarray:
        if self.stamps_ns is not None:
            return np.asarray(self.stamps_ns, dtype=np.int64)
        return m.frame_stamp_ns(np.arange(self.num_frames), self.fps)


@dataclass
class ImuTrack:
    """IMU samples in the headset frame: stamps_ns (N,), angular_velocity (N, 3) rad/s,
    linear_acceleration (N, 3) m/s^2 (specific force, includes gravity), quat (N, 4) or None."""

    stamps_ns: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    quat: np.ndarray | None = None


@dataclass
class CameraTrack:
    """A camera's intrinsics (3x3 K, image size), published once per motion frame."""

    k: np.ndarray
    width: int
    height: int
    d: np.ndarray | None = None
    distortion_model: str = "plumb_bob"


def synthesise_imu(track: MotionTrack) -> ImuTrack:
    """An ideal IMU at the headset from its trajectory (for sources without one).

    Angular velocity = rotation vector of R_{t-1}^T R_t times fps (headset frame; frame 0 copies
    frame 1). Linear acceleration = R_t^T (a_world + g z), a_world by central second differences of
    the position (the ends copy their neighbours), so a headset at rest reads +9.81 m/s^2 along its
    up axis. No noise, no bias; at 30 fps the acceleration is coarse.
    """
    rot = quat_to_matrix(track.head_quat)
    f, fps = track.num_frames, track.fps
    omega = np.zeros((f, 3))
    if f > 1:
        omega[1:] = matrix_to_axis_angle(np.swapaxes(rot[:-1], -1, -2) @ rot[1:]) * fps
        omega[0] = omega[1]
    acc = np.zeros((f, 3))
    p = np.asarray(track.head_position, dtype=np.float64)
    if f > 2:
        acc[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) * fps * fps
        acc[0], acc[-1] = acc[1], acc[-2]
    specific = acc + np.array([0.0, 0.0, GRAVITY])
    local = np.einsum("fba,fb->fa", rot, specific)
    return ImuTrack(track.stamps(), omega, local, np.asarray(track.head_quat))


def _imu_msg(imu: ImuTrack, i: int) -> tuple[object, int]:
    q = None if imu.quat is None else imu.quat[i]
    s = int(imu.stamps_ns[i])
    return m.imu(s, HEAD_FRAME, imu.angular_velocity[i], imu.linear_acceleration[i], q), s


def write_motion_bag(
    output_bag: Path,
    track: MotionTrack,
    imu: ImuTrack | None = None,
    camera: CameraTrack | None = None,
    fov: FovConfig | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Write the standard topics of one take to a new rosbag2 folder; returns its path."""
    output_bag = Path(output_bag)
    n = track.num_frames
    stamps = track.stamps()
    head_rot = quat_to_matrix(track.head_quat)
    valid = np.ones((n, 2), bool) if track.wrist_valid is None else np.asarray(track.wrist_valid)
    seen = hands_visible(track.head_position, head_rot, track.wrist_position, fov) & valid
    kps = track.hand_keypoints
    kp_ok = None if kps is None else np.isfinite(kps).all(axis=(-1, -2))
    with BagWriter(output_bag, overwrite=overwrite) as w:
        w.add_topic(TOPIC_HMD_POSE, "geometry_msgs/msg/PoseStamped")
        w.add_topic(TOPIC_TF, "tf2_msgs/msg/TFMessage")
        if imu is not None:
            w.add_topic(TOPIC_IMU, "sensor_msgs/msg/Imu")
        if camera is not None:
            w.add_topic(TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo")
        w.add_topic(TOPIC_GT_HANDS, "dsposer_msgs/msg/HandObservations")
        w.add_topic(TOPIC_DEVICE_HANDS, "dsposer_msgs/msg/HandObservations")
        if track.body_position is not None:
            w.add_topic(TOPIC_GT_BODY, "dsposer_msgs/msg/BodyPose")
        imu_i = 0
        for i in tqdm(range(n), desc=output_bag.name, unit="frame", disable=not progress):
            t = int(stamps[i])
            while imu is not None and imu_i < len(imu.stamps_ns) and imu.stamps_ns[imu_i] <= t:
                msg, s = _imu_msg(imu, imu_i)  # IMU up to this frame: the bag stays time-ordered
                w.write(TOPIC_IMU, msg, s)
                imu_i += 1
            pos, quat = track.head_position[i], track.head_quat[i]
            w.write(TOPIC_HMD_POSE, m.pose_stamped(t, WORLD, pos, quat), t)
            tf = m.transform_stamped(t, WORLD, HEAD_FRAME, pos, quat)
            w.write(TOPIC_TF, m.tf_message([tf]), t)
            if camera is not None:
                info = m.camera_info(
                    t,
                    CAMERA_FRAME,
                    camera.k,
                    camera.width,
                    camera.height,
                    camera.d,
                    camera.distortion_model,
                )
                w.write(TOPIC_CAMERA_INFO, info, t)
            gt, dev = [], []
            for h in range(2):
                wq = None if track.wrist_quat is None else track.wrist_quat[i, h]
                kp = kps[i, h] if kps is not None and kp_ok is not None and kp_ok[i, h] else None
                wp = track.wrist_position[i, h]
                gt.append(
                    m.hand_observation(bool(valid[i, h]), m.SOURCE_GROUND_TRUTH, wp, wq, 1.0, kp)
                )
                dev.append(
                    m.hand_observation(bool(seen[i, h]), m.SOURCE_SIMULATED_FOV, wp, wq, 1.0, kp)
                )
            w.write(TOPIC_GT_HANDS, m.hand_observations(t, WORLD, gt[0], gt[1]), t)
            w.write(TOPIC_DEVICE_HANDS, m.hand_observations(t, WORLD, dev[0], dev[1]), t)
            if track.body_position is not None:
                keep = np.ones(len(track.body_joint_names), bool)
                if track.body_valid is not None:
                    keep = np.asarray(track.body_valid[i], bool)
                if not keep.any():
                    continue  # no annotated joint in this frame: no BodyPose
                names = [nm for nm, k in zip(track.body_joint_names, keep, strict=True) if k]
                bq = None if track.body_quat is None else track.body_quat[i][keep]
                body = m.body_pose(
                    t, WORLD, track.body_position[i][keep], bq, names, track.body_skeleton
                )
                w.write(TOPIC_GT_BODY, body, t)
        while imu is not None and imu_i < len(imu.stamps_ns):
            msg, s = _imu_msg(imu, imu_i)
            w.write(TOPIC_IMU, msg, s)
            imu_i += 1
    return output_bag
