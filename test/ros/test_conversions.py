"""Message -> numpy conversions on bad input: a reason to count, never a numpy RuntimeWarning."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dsposer_msgs.msg import HandObservations
from geometry_msgs.msg import PoseStamped

from dsposer_ros.errors import InvalidInputError
from dsposer_ros.ros.conversions import (
    checked_hand,
    checked_head_pose,
    hand_observation,
    hand_observations_to_numpy,
)

BAD_VALUES = (np.nan, np.inf, -np.inf, 1e300, -1e308, 0.0)


def head(position: tuple[float, ...], quat: tuple[float, ...]) -> PoseStamped:
    msg = PoseStamped()
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = position
    o.x, o.y, o.z, o.w = quat
    return msg


@pytest.fixture(autouse=True)
def warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            yield


def test_head_poses_with_bad_values_are_invalid() -> None:
    assert checked_head_pose(head((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)))[1].tolist() == [1, 2, 3]
    for bad in BAD_VALUES:
        for i in range(4):
            quat = [0.0, 0.0, 0.0, 1.0]
            quat[i] = bad
            if quat == [0.0, 0.0, 0.0, 1.0]:
                continue
            with pytest.raises(InvalidInputError, match=r"head pose .*quaternion"):
                checked_head_pose(head((0.0, 0.0, 1.6), tuple(quat)))
        if bad != 0.0:
            with pytest.raises(InvalidInputError, match="head pose position"):
                checked_head_pose(head((bad, 0.0, 1.6), (0.0, 0.0, 0.0, 1.0)))


def test_hands_with_bad_values_are_dropped_with_a_reason() -> None:
    msg = HandObservations()
    msg.left = hand_observation(True, np.array([1e300, 0.0, 1.0]), np.array([0.0, 0, 0, 1]))
    msg.right = hand_observation(True, np.array([0.5, 0.0, 1.0]), np.zeros(4))
    for d in (3, 9):
        visible, hands, problems = hand_observations_to_numpy(msg, d)
        assert not visible.any() and np.all(hands == 0)
        assert problems == ["visible hand position beyond 100 km", "visible hand zero quaternion"]
    position_only = hand_observation(True, np.array([0.5, 0.0, 1.0]))
    position_only.wrist_pose.orientation.w = 0.0  # ignored: has_orientation is false
    assert checked_hand(position_only)[1] is None
