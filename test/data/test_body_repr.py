"""Body vectors: local rotations + canonical root rotation, FK back to the joints with the head on
the headset, heading invariance."""

from __future__ import annotations

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import (
    BODY_DIM,
    bone_offsets,
    decode_body,
    encode_body,
    forward_kinematics,
    local_rotations,
)
from dsposer_ros.geometry import axis_rotation, matrix_to_rot6d, rot6d_to_matrix
from dsposer_ros.training.body_data import synthetic_takes


def _windows(n: int = 3, t: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    takes = synthetic_takes(n, t, seed=3)
    joints = np.stack([x[1] for x in takes])
    rot6d = np.stack([x[2] for x in takes])
    head = np.stack([x[3] for x in takes])
    return joints, rot6d, head


def test_fk_of_local_rotations_gives_the_joints_back() -> None:
    joints, rot6d, _ = _windows()
    glob = rot6d_to_matrix(rot6d)
    local = local_rotations(glob)
    pos, glob2 = forward_kinematics(local, joints[..., 0, :], bone_offsets(joints, glob)[:, None])
    np.testing.assert_allclose(pos, joints, atol=1e-9)
    np.testing.assert_allclose(glob2, glob, atol=1e-9)


def test_encode_decode_round_trip() -> None:
    joints, rot6d, head = _windows()
    w = encode_body(joints, rot6d, head)
    assert w.body.shape == (3, 40, BODY_DIM) and w.offsets_m.shape == (3, 22, 3)
    assert w.body.shape == (3, 40, BODY_DIM) == (3, 40, 132)
    pos, glob = decode_body(w.body, w.offsets_m, w.frame, w.head_m)
    np.testing.assert_allclose(pos, joints, atol=1e-5)
    np.testing.assert_allclose(matrix_to_rot6d(glob), rot6d, atol=1e-5)
    # without the headset: canonical axes, pelvis at the origin
    local, _ = decode_body(w.body, w.offsets_m)
    np.testing.assert_allclose(local[..., skeleton.PELVIS, :], 0.0, atol=1e-12)
    np.testing.assert_allclose(
        np.linalg.norm(local - local[..., :1, :], axis=-1),
        np.linalg.norm(joints - joints[..., :1, :], axis=-1),
        atol=1e-5,
    )


def test_body_vector_ignores_where_the_wearer_stands_and_faces() -> None:
    joints, rot6d, head = _windows()
    rz = axis_rotation("z", 1.1)
    shift = np.array([2.0, -3.0, 0.0])
    joints2 = joints @ rz.T + shift
    rot6d2 = matrix_to_rot6d(rz @ rot6d_to_matrix(rot6d))
    head2 = head.copy()
    head2[..., 0:3] = head[..., 0:3] @ rz.T
    head2[..., 3:6] = head[..., 3:6] @ rz.T
    head2[..., 12:15] = head[..., 12:15] @ rz.T + shift
    a, b = encode_body(joints, rot6d, head), encode_body(joints2, rot6d2, head2)
    np.testing.assert_allclose(a.body, b.body, atol=1e-5)
    pos, _ = decode_body(b.body, b.offsets_m, b.frame, b.head_m)
    np.testing.assert_allclose(pos, joints2, atol=1e-5)
