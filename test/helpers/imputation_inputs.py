"""Head poses and hand observations at 30 Hz for the imputation node's tests."""

from __future__ import annotations

import numpy as np
from dsposer_msgs.msg import HandObservation, HandObservations
from geometry_msgs.msg import PoseStamped
from helpers.ros_probe import stamped

from dsposer_ros.ros.conversions import hand_observation, numpy_to_pose

PERIOD_NS = 33_333_333
BASE_NS = 1_700_000_000_000_000_000


def head_msg(i: int, t0: int = BASE_NS) -> PoseStamped:
    msg = PoseStamped()
    msg.pose = numpy_to_pose(np.array([0.5 + 0.01 * i, 0.0, 1.6]))
    return stamped(msg, t0 + i * PERIOD_NS)


def hands_msg(i: int, visible: tuple[bool, bool], t0: int = BASE_NS) -> HandObservations:
    msg = HandObservations()
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    pos = [np.array([0.8 + 0.01 * i, 0.2, 1.1]), np.array([0.8 + 0.01 * i, -0.2, 1.1])]
    msg.left, msg.right = (
        hand_observation(v, p, quat, source=HandObservation.SOURCE_SIMULATED_FOV)
        for v, p in zip(visible, pos, strict=True)
    )
    return stamped(msg, t0 + i * PERIOD_NS)
