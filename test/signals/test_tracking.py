"""Head and hand tracking features."""

import numpy as np
import pytest

from dsposer_ros import skeleton as sk
from dsposer_ros.geometry import axis_rotation, matrix_to_quat, matrix_to_rot6d, quat_to_matrix
from dsposer_ros.signals import tracking as tr


def test_head_signal_known_answer() -> None:
    t = 5
    rots = axis_rotation("z", np.deg2rad(10.0) * np.arange(t))  # 10 deg yaw per frame
    pos = np.stack([0.02 * np.arange(t), np.zeros(t), np.full(t, 1.6)], axis=-1)
    h = tr.head_signal(pos, rots)
    assert h.shape == (t, 18)
    np.testing.assert_allclose(h[:, tr.HEAD_ROT6D], matrix_to_rot6d(rots))
    np.testing.assert_allclose(h[0, tr.HEAD_ROTVEL6D], tr.IDENTITY_6D)
    step = matrix_to_rot6d(axis_rotation("z", np.deg2rad(10.0)))
    np.testing.assert_allclose(h[1:, tr.HEAD_ROTVEL6D], np.tile(step, (t - 1, 1)), atol=1e-12)
    np.testing.assert_allclose(h[:, tr.HEAD_POSITION], pos)
    np.testing.assert_allclose(h[0, tr.HEAD_VELOCITY], 0.0)
    np.testing.assert_allclose(
        h[1:, tr.HEAD_VELOCITY], np.tile([0.02, 0, 0], (t - 1, 1)), atol=1e-12
    )


def test_rotational_velocity_is_in_the_previous_frame() -> None:
    # R_{t-1}^T R_t: a roll step after a 90 deg yaw is still a roll (about local x)
    r0 = axis_rotation("z", np.pi / 2)
    r1 = r0 @ axis_rotation("x", 0.1)
    h = tr.head_signal(np.zeros((2, 3)), np.stack([r0, r1]))
    np.testing.assert_allclose(h[1, tr.HEAD_ROTVEL6D], matrix_to_rot6d(axis_rotation("x", 0.1)))


def test_streaming_equals_offline() -> None:
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(20, 4))
    pos = rng.normal(size=(20, 3))
    offline = tr.head_signal_from_poses(pos, quats)
    stream = tr.HeadSignalStream()
    online = np.stack([stream.update(p, q) for p, q in zip(pos, quats, strict=True)])
    np.testing.assert_allclose(online, offline, atol=1e-12)
    stream.reset()
    np.testing.assert_allclose(
        stream.update(pos[5], quats[5]), tr.head_signal_step(pos[5], quats[5])
    )
    # flipping a quaternion's sign changes nothing
    np.testing.assert_allclose(tr.head_signal_step(pos[1], -quats[1], pos[0], quats[0]), offline[1])


def test_hmd_alignment_recovers_a_known_rig_offset() -> None:
    rng = np.random.default_rng(1)
    f = 200
    yaw = rng.uniform(-np.pi, np.pi, f)
    a_true = axis_rotation("x", 0.4) @ axis_rotation("z", 1.0) @ axis_rotation("y", -0.2)
    r_hmd = axis_rotation("z", yaw) @ axis_rotation("y", rng.normal(0, 0.05, f))  # small nods
    head_rot = r_hmd @ a_true.T
    joints = np.zeros((f, 22, 3))
    left = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros(f)], axis=-1)  # facing (cos, sin, 0)
    for i, sign in ((sk.LEFT_HIP, 1), (sk.RIGHT_HIP, -1), (sk.LEFT_SHOULDER, 1)):
        joints[:, i] = sign * 0.1 * left
    joints[:, sk.RIGHT_SHOULDER] = -0.2 * left + np.array([0, 0, 0.5])
    facing = tr.facing_direction(joints)
    np.testing.assert_allclose(facing[:, :2], np.stack([np.cos(yaw), np.sin(yaw)], -1), atol=1e-9)
    a = tr.estimate_hmd_alignment(head_rot, joints)
    np.testing.assert_allclose(a, a_true, atol=0.01)
    np.testing.assert_allclose(a.T @ a, np.eye(3), atol=1e-12)


def test_hand_features() -> None:
    rng = np.random.default_rng(2)
    joints = rng.normal(size=(4, 22, 3))
    rots = quat_to_matrix(rng.normal(size=(4, 22, 4)))
    h9 = tr.hands_from_joints(joints, rots, "position_rot6d")
    assert h9.shape == (4, 2, 9)
    np.testing.assert_allclose(h9[:, 0, :3], joints[:, sk.LEFT_WRIST])
    np.testing.assert_allclose(h9[:, 1, 3:], matrix_to_rot6d(rots[:, sk.RIGHT_WRIST]))
    h3 = tr.hands_from_joints(joints, None, "position")
    np.testing.assert_allclose(h3, joints[:, [sk.LEFT_WRIST, sk.RIGHT_WRIST]])
    with pytest.raises(ValueError):
        tr.hand_signal(joints[:, :2], None, "position_rot6d")
    with pytest.raises(ValueError):
        tr.hand_signal(joints[:, :2], None, "rot6d")  # type: ignore[arg-type]
    assert tr.HAND_DIMS == {"position_rot6d": 9, "position": 3}
    assert matrix_to_quat(np.eye(3))[3] == 1.0
