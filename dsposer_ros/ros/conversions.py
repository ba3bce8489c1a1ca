"""Messages <-> numpy, in one place. Stamps are integer nanoseconds; positions metres."""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from dsposer_msgs.msg import HandObservation, HandObservations, ImputedHandTrajectory
from geometry_msgs.msg import Point, Pose, PoseStamped

from dsposer_ros.errors import InvalidInputError
from dsposer_ros.geometry import (
    checked_unit_quaternion,
    matrix_to_quat,
    matrix_to_rot6d,
    quat_to_matrix,
    rot6d_to_matrix,
)

NS = 1_000_000_000
# Coordinates beyond this (m) are garbage, not a place: squaring them must not overflow later.
MAX_COORDINATE_M = 1e5


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


def to_stamp(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), NS)
    return Time(sec=sec, nanosec=nanosec)


def pose_to_numpy(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Pose -> position (3,), quaternion xyzw (4,)."""
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])


def numpy_to_pose(position: np.ndarray, quat_xyzw: np.ndarray | None = None) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    q = np.array([0.0, 0.0, 0.0, 1.0]) if quat_xyzw is None else quat_xyzw
    o = pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    return pose


def pose_stamped_to_numpy(msg: PoseStamped) -> tuple[int, np.ndarray, np.ndarray]:
    position, quat = pose_to_numpy(msg.pose)
    return stamp_ns(msg.header.stamp), position, quat


def checked_position(position: np.ndarray, what: str) -> np.ndarray:
    """The position if finite and within MAX_COORDINATE_M; InvalidInputError otherwise."""
    if not np.all(np.isfinite(position)):
        raise InvalidInputError(f"{what} position not finite")
    if np.max(np.abs(position)) > MAX_COORDINATE_M:
        raise InvalidInputError(f"{what} position beyond {MAX_COORDINATE_M / 1000:g} km")
    return position


def checked_pose(pose: Pose, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Pose -> position (3,), unit quaternion xyzw (4,); InvalidInputError (reason names `what`)
    for non-finite or huge positions and zero, non-finite or far-from-unit quaternions."""
    position, quat = pose_to_numpy(pose)
    unit, problem = checked_unit_quaternion(quat)
    if unit is None:
        raise InvalidInputError(f"{what} {problem}")
    return checked_position(position, what), unit


def checked_head_pose(msg: PoseStamped) -> tuple[int, np.ndarray, np.ndarray]:
    """PoseStamped -> stamp (ns), position, unit quaternion; InvalidInputError if unusable."""
    position, quat = checked_pose(msg.pose, "head pose")
    return stamp_ns(msg.header.stamp), position, quat


def checked_hand(hand: HandObservation) -> tuple[np.ndarray, np.ndarray | None]:
    """A visible hand -> wrist position, unit quaternion (None without has_orientation);
    InvalidInputError if unusable."""
    if not hand.has_orientation:
        position, _ = pose_to_numpy(hand.wrist_pose)
        return checked_position(position, "hand"), None
    return checked_pose(hand.wrist_pose, "hand")


def hand_vector(hand: HandObservation, hand_dimensions: int) -> np.ndarray | None:
    """One observed hand as the model's vector (D = 3 or 9); None if it cannot fill D;
    InvalidInputError if its pose is unusable."""
    position, quat = checked_hand(hand)
    if hand_dimensions == 3:
        return position
    if quat is None:
        return None
    return np.concatenate([position, matrix_to_rot6d(quat_to_matrix(quat))])


def hand_observations_to_numpy(
    msg: HandObservations, hand_dimensions: int
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """-> visible (2,), hands (2, D) (zeros where not visible), problems found."""
    visible = np.zeros(2, dtype=bool)
    hands = np.zeros((2, hand_dimensions))
    problems: list[str] = []
    for i, hand in enumerate((msg.left, msg.right)):
        if not hand.visible:
            continue
        try:
            vector = hand_vector(hand, hand_dimensions)
        except InvalidInputError as err:
            problems.append(f"visible {err.reason}")
            continue
        if vector is None:
            problems.append("visible hand without orientation for a 9-D model")
            continue
        visible[i] = True
        hands[i] = vector
    return visible, hands, problems


def hand_observation(
    visible: bool,
    position: np.ndarray | None = None,
    quat_xyzw: np.ndarray | None = None,
    *,
    confidence: float = 1.0,
    source: int = HandObservation.SOURCE_UNKNOWN,
    keypoints: np.ndarray | None = None,
) -> HandObservation:
    hand = HandObservation(visible=bool(visible), source=int(source))
    if not visible:
        hand.wrist_pose.orientation.w = 1.0
        return hand
    hand.confidence = float(confidence)
    hand.wrist_pose = numpy_to_pose(np.asarray(position), quat_xyzw)
    hand.has_orientation = quat_xyzw is not None
    if keypoints is not None:
        hand.keypoints = [Point(x=float(k[0]), y=float(k[1]), z=float(k[2])) for k in keypoints]
    return hand


def imputed_trajectory_msg(
    stamps_ns: np.ndarray,
    mean: np.ndarray,
    aleatoric: np.ndarray,
    epistemic: np.ndarray,
    observed: np.ndarray,
    *,
    frame_id: str,
    representation: str,
    dimension_names: list[str] | tuple[str, ...],
    ensemble_size: int,
) -> ImputedHandTrajectory:
    """(T,) stamps and (T, 2, D) arrays -> ImputedHandTrajectory (flat row-major arrays)."""
    msg = ImputedHandTrajectory()
    msg.header.frame_id = frame_id
    msg.header.stamp = to_stamp(int(stamps_ns[-1]))
    msg.stamps = [to_stamp(int(s)) for s in stamps_ns]
    msg.representation = representation
    msg.hand_dimensions = int(mean.shape[-1])
    msg.dimension_names = list(dimension_names)
    msg.ensemble_size = int(ensemble_size)
    msg.mean = np.asarray(mean, np.float32).ravel().tolist()
    msg.aleatoric_variance = np.asarray(aleatoric, np.float32).ravel().tolist()
    msg.epistemic_variance = np.asarray(epistemic, np.float32).ravel().tolist()
    msg.observed = [bool(v) for v in np.asarray(observed).ravel()]
    return msg


def imputed_trajectory_to_numpy(msg: Any) -> dict[str, np.ndarray]:
    """ImputedHandTrajectory (rclpy or rosbags object) -> stamps (T,), arrays (T, 2, D)."""
    t, d = len(msg.stamps), int(msg.hand_dimensions)
    shape = (t, 2, d)
    return {
        "stamps_ns": np.array([stamp_ns(s) for s in msg.stamps], dtype=np.int64),
        "mean": np.asarray(msg.mean, np.float64).reshape(shape),
        "aleatoric": np.asarray(msg.aleatoric_variance, np.float64).reshape(shape),
        "epistemic": np.asarray(msg.epistemic_variance, np.float64).reshape(shape),
        "observed": np.asarray(msg.observed, bool).reshape(t, 2),
    }


def hand_pose_from_vector(vector: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """A D = 3 or 9 hand vector -> position, quaternion (None for D = 3)."""
    if vector.shape[-1] < 9:
        return vector[:3], None
    return vector[:3], matrix_to_quat(rot6d_to_matrix(vector[3:9]))
