"""numpy -> rosbags typestore messages (the types of dsposer_ros.bags.io.get_typestore()).

Positions in metres, quaternions xyzw, stamps in integer nanoseconds since the epoch. No rclpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.bags.io import get_typestore

BASE_STAMP_NS: Final = 1_700_000_000 * 1_000_000_000  # converters' fixed epoch-like start
IDENTITY_QUAT: Final = np.array([0.0, 0.0, 0.0, 1.0])

# dsposer_msgs/HandObservation SOURCE_* constants (mirrors of the .msg; checked in the tests).
SOURCE_UNKNOWN: Final = 0
SOURCE_EGOCENTRIC_VIDEO: Final = 1
SOURCE_DEVICE_TRACKING: Final = 2
SOURCE_SIMULATED_FOV: Final = 3
SOURCE_GROUND_TRUTH: Final = 4


def _t(name: str) -> Any:
    return get_typestore().types[name]


def frame_stamp_ns(frame: int | np.ndarray, fps: float, base_ns: int = BASE_STAMP_NS) -> Any:
    """Stamp of frame ``frame`` at ``fps``: base + round(frame / fps * 1e9) ns."""
    return base_ns + np.round(np.asarray(frame, dtype=np.float64) * 1e9 / fps).astype(np.int64)


def time_msg(stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _t("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    return _t("std_msgs/msg/Header")(stamp=time_msg(stamp_ns), frame_id=frame_id)


def point(p: Sequence[float] | np.ndarray) -> Any:
    x, y, z = (float(v) for v in p)
    return _t("geometry_msgs/msg/Point")(x=x, y=y, z=z)


def vector3(v: Sequence[float] | np.ndarray) -> Any:
    x, y, z = (float(a) for a in v)
    return _t("geometry_msgs/msg/Vector3")(x=x, y=y, z=z)


def quaternion(q: Sequence[float] | np.ndarray) -> Any:
    x, y, z, w = (float(a) for a in q)
    return _t("geometry_msgs/msg/Quaternion")(x=x, y=y, z=z, w=w)


def pose(position: np.ndarray, quat_xyzw: np.ndarray | None = None) -> Any:
    q = IDENTITY_QUAT if quat_xyzw is None else quat_xyzw
    return _t("geometry_msgs/msg/Pose")(position=point(position), orientation=quaternion(q))


def pose_stamped(stamp_ns: int, frame_id: str, position: np.ndarray, quat_xyzw: np.ndarray) -> Any:
    return _t("geometry_msgs/msg/PoseStamped")(
        header=header(stamp_ns, frame_id), pose=pose(position, quat_xyzw)
    )


def transform_stamped(
    stamp_ns: int, parent: str, child: str, translation: np.ndarray, quat_xyzw: np.ndarray
) -> Any:
    tf = _t("geometry_msgs/msg/Transform")(
        translation=vector3(translation), rotation=quaternion(quat_xyzw)
    )
    return _t("geometry_msgs/msg/TransformStamped")(
        header=header(stamp_ns, parent), child_frame_id=child, transform=tf
    )


def tf_message(transforms: Sequence[Any]) -> Any:
    return _t("tf2_msgs/msg/TFMessage")(transforms=list(transforms))


def hand_observation(
    visible: bool,
    source: int,
    position: np.ndarray | None = None,
    quat_xyzw: np.ndarray | None = None,
    confidence: float = 1.0,
    keypoints: np.ndarray | None = None,
) -> Any:
    """One hand. Invisible hands carry zero position, identity orientation, no keypoints."""
    cls = _t("dsposer_msgs/msg/HandObservation")
    if not visible or position is None:
        return cls(
            visible=False, confidence=0.0, source=source, wrist_pose=pose(np.zeros(3)),
            has_orientation=False, keypoints=[],
        )  # fmt: skip
    kps = [] if keypoints is None else [point(k) for k in np.asarray(keypoints).reshape(-1, 3)]
    return cls(
        visible=True, confidence=float(confidence), source=source,
        wrist_pose=pose(position, quat_xyzw), has_orientation=quat_xyzw is not None, keypoints=kps,
    )  # fmt: skip


def hand_observations(stamp_ns: int, frame_id: str, left: Any, right: Any) -> Any:
    return _t("dsposer_msgs/msg/HandObservations")(
        header=header(stamp_ns, frame_id), left=left, right=right
    )


def body_pose(
    stamp_ns: int,
    frame_id: str,
    positions: np.ndarray,
    quats_xyzw: np.ndarray | None = None,
    joint_names: Sequence[str] = skeleton.JOINT_NAMES,
    skeleton_name: str = skeleton.SKELETON_NAME,
    body_id: str = "0",
    position_std: np.ndarray | None = None,
    num_samples: int = 0,
) -> Any:
    """(J, 3) positions (+ (J, 4) global orientations) -> dsposer_msgs/BodyPose."""
    positions = np.asarray(positions).reshape(-1, 3)
    if len(joint_names) != len(positions):
        raise ValueError(f"{len(joint_names)} joint names for {len(positions)} positions")
    quats = [None] * len(positions) if quats_xyzw is None else list(np.asarray(quats_xyzw))
    return _t("dsposer_msgs/msg/BodyPose")(
        header=header(stamp_ns, frame_id),
        body_id=body_id,
        skeleton=skeleton_name,
        joint_names=list(joint_names),
        poses=[pose(p, q) for p, q in zip(positions, quats, strict=True)],
        position_std=np.asarray([] if position_std is None else position_std, dtype=np.float32),
        num_samples=num_samples,
    )


def imu(
    stamp_ns: int,
    frame_id: str,
    angular_velocity: np.ndarray,
    linear_acceleration: np.ndarray,
    quat_xyzw: np.ndarray | None = None,
) -> Any:
    """sensor_msgs/Imu, covariances zero (unknown); no orientation: orientation_covariance[0] -1."""
    ocov = np.zeros(9)
    if quat_xyzw is None:
        ocov[0] = -1.0
    return _t("sensor_msgs/msg/Imu")(
        header=header(stamp_ns, frame_id),
        orientation=quaternion(IDENTITY_QUAT if quat_xyzw is None else quat_xyzw),
        orientation_covariance=ocov,
        angular_velocity=vector3(angular_velocity),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vector3(linear_acceleration),
        linear_acceleration_covariance=np.zeros(9),
    )


def camera_info(
    stamp_ns: int,
    frame_id: str,
    k: np.ndarray,
    width: int,
    height: int,
    d: np.ndarray | None = None,
    distortion_model: str = "plumb_bob",
) -> Any:
    """sensor_msgs/CameraInfo for a pinhole K (3x3); P = [K | 0], R = I."""
    k = np.asarray(k, dtype=np.float64).reshape(3, 3)
    p = np.zeros((3, 4))
    p[:, :3] = k
    roi = _t("sensor_msgs/msg/RegionOfInterest")(
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return _t("sensor_msgs/msg/CameraInfo")(
        header=header(stamp_ns, frame_id),
        height=int(height),
        width=int(width),
        distortion_model=distortion_model,
        d=np.asarray(np.zeros(5) if d is None else d, dtype=np.float64),
        k=k.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
