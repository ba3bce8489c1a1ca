"""Visibility threshold and projection of a predicted hand into an image ROI."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.detection.lift import optical_pose_from_body, project
from dsposer_ros.detection.visibility import is_visible, project_hand_roi
from dsposer_ros.errors import DetectionError

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def test_is_visible_threshold():
    assert is_visible(0.8, 0.5) and is_visible(0.5, 0.5)
    assert not is_visible(0.49, 0.5) and not is_visible(None) and not is_visible(float("nan"))
    with pytest.raises(DetectionError):
        is_visible(0.9, 1.5)


def test_roi_contains_projection_and_grows_with_uncertainty():
    t = optical_pose_from_body(np.eye(4))  # camera at origin looking along world +x
    mean = np.array([0.6, -0.1, -0.2])  # ahead, right, below
    small = project_hand_roi(mean, np.eye(3) * 1e-4, K, t, (640, 480))
    big = project_hand_roi(mean, np.eye(3) * 4e-3, K, t, (640, 480))
    assert small is not None and big is not None
    # optical point: x = -y_world = 0.1, y = -z_world = 0.2, z = 0.6
    u, v = project(np.array([[0.1, 0.2, 0.6]]), K)[0]
    assert np.allclose(small.centre, (u, v))
    assert small.x0 < u < small.x1 and small.y0 < v < small.y1
    assert big.width > small.width and big.height > small.height
    # hand radius 0.1 m at 0.6 m with f = 500 -> at least 83 px half-width
    assert small.width >= 2 * 500 * 0.1 / 0.6 - 1e-6


def test_roi_none_behind_or_outside():
    t = optical_pose_from_body(np.eye(4))
    assert project_hand_roi(np.array([-0.5, 0.0, 0.0]), np.eye(3) * 1e-4, K, t, (640, 480)) is None
    assert project_hand_roi(np.array([0.5, 3.0, 0.0]), np.eye(3) * 1e-4, K, t, (640, 480)) is None
    with pytest.raises(DetectionError):
        project_hand_roi(np.zeros(3), -np.eye(3), K, t, (640, 480))
    with pytest.raises(DetectionError):
        project_hand_roi(np.array([0.5, 0, 0]), np.eye(3), np.zeros((3, 3)), t, (640, 480))
