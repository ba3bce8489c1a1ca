"""Small bags written by the tests themselves: standard and custom messages."""

from __future__ import annotations

from pathlib import Path

from dsposer_ros.bags.io import BagWriter, get_typestore

BASE_NS = 1_700_000_000_000_000_000
PERIOD_NS = 33_333_333


def write_sample_bag(path: Path, frames: int = 45) -> Path:
    ts = get_typestore().types
    time_t, header_t = ts["builtin_interfaces/msg/Time"], ts["std_msgs/msg/Header"]
    point_t, quat_t, pose_t = (
        ts["geometry_msgs/msg/Point"],
        ts["geometry_msgs/msg/Quaternion"],
        ts["geometry_msgs/msg/Pose"],
    )
    hand_t, hands_t = (
        ts["dsposer_msgs/msg/HandObservation"],
        ts["dsposer_msgs/msg/HandObservations"],
    )
    with BagWriter(path) as bag:
        for i in range(frames):
            stamp_ns = BASE_NS + i * PERIOD_NS
            header = header_t(
                stamp=time_t(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="world"
            )
            pose = pose_t(
                position=point_t(x=0.01 * i, y=-0.2, z=1.6),
                orientation=quat_t(x=0.0, y=0.0, z=0.0, w=1.0),
            )
            bag.write(
                "/hmd/pose", ts["geometry_msgs/msg/PoseStamped"](header=header, pose=pose), stamp_ns
            )
            keypoints = [point_t(x=0.001 * k, y=0.0, z=1.0) for k in range(21)] if i % 2 else []
            hand = hand_t(
                visible=i % 3 == 0,
                confidence=0.5,
                source=hand_t.SOURCE_SIMULATED_FOV,
                wrist_pose=pose,
                has_orientation=True,
                keypoints=keypoints,
            )
            bag.write("/hands/device", hands_t(header=header, left=hand, right=hand), stamp_ns)
    return path
