"""The plain MLP yardstick's inputs and targets do not depend on where the wearer stands."""

from __future__ import annotations

import numpy as np

from dsposer_ros.geometry import matrix_to_rot6d, rot6d_to_matrix
from dsposer_ros.training.plain_mlp_baseline import canonical, targets


def _yaw(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, t = 3, 40
    rot = np.stack([[_yaw(a) @ _yaw(0.1 * k) for k in range(t)] for a in rng.uniform(-3, 3, n)])
    head = np.zeros((n, t, 18))
    head[..., 0:6] = matrix_to_rot6d(rot)
    head[..., 12:15] = rng.normal(size=(n, t, 3)) + np.array([0.0, 0.0, 1.6])
    head[..., 15:18] = rng.normal(size=(n, t, 3)) * 0.01
    hands = rng.normal(size=(n, t, 2, 9))
    joints = rng.normal(size=(n, t, 22, 3))
    return head, hands, joints


def _moved(head, hands, joints, yaw: float, shift: np.ndarray):
    r = _yaw(yaw)
    head, hands, joints = head.copy(), hands.copy(), joints.copy()
    head[..., 0:6] = matrix_to_rot6d(r @ rot6d_to_matrix(head[..., 0:6]))
    head[..., 12:15] = head[..., 12:15] @ r.T + shift
    head[..., 15:18] = head[..., 15:18] @ r.T
    hands[..., 0:3] = hands[..., 0:3] @ r.T + shift
    joints = joints @ r.T + shift
    return head, hands, joints


def test_inputs_and_targets_are_the_same_wherever_the_wearer_stands_and_faces() -> None:
    head, hands, joints = _scene(np.random.default_rng(0))
    x, rot = canonical(head, hands)
    y = targets(head, joints, rot)
    head2, hands2, joints2 = _moved(head, hands, joints, 1.3, np.array([2.0, -1.0, 0.0]))
    x2, rot2 = canonical(head2, hands2)
    np.testing.assert_allclose(x2, x, atol=1e-5)
    np.testing.assert_allclose(targets(head2, joints2, rot2), y, atol=1e-5)
    assert x.shape == (3, 40 * (3 + 9 + 3 + 6))
    assert canonical(head, None)[0].shape == (3, 40 * 15)
