"""Tracking signals: the head's 18-D feature and the hands' 9-D / 3-D features.

Head (18) = [6D rotation, 6D rotational velocity of R_{t-1}^T R_t, position (m),
velocity (m/frame) = p_t - p_{t-1}], the AvatarPoser/AGRoL representation. The rotation is the
*headset* frame (x forward, y left, z up, like a REP 103 body frame), so the features computed
offline from mocap equal those computed live from a headset's geometry_msgs/PoseStamped.

For mocap, the headset frame is the head joint's frame times a fixed rig alignment A
(:func:`estimate_hmd_alignment`), found from the data: A's x column is the body's facing direction
and its z column the world up, both expressed in the head joint's frame and averaged over frames.

Hands: "position_rot6d" (9) = [wrist position (m), 6D of the wrist's global rotation] or
"position" (3) = wrist position. Hand index 0 = left, 1 = right.

The first frame of a sequence has no predecessor: its velocity is zero and its rotational
velocity the identity (6D [1, 0, 0, 0, 1, 0]).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.geometry import matrix_to_rot6d, normalize, quat_to_matrix

HEAD_DIM: Final = 18
HAND_DIMS: Final[dict[str, int]] = {"position_rot6d": 9, "position": 3}
HandRepr = Literal["position_rot6d", "position"]
IDENTITY_6D: Final = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
UP: Final = np.array([0.0, 0.0, 1.0])  # REP 103

# Slices of the 18-D head vector.
HEAD_ROT6D: Final = slice(0, 6)
HEAD_ROTVEL6D: Final = slice(6, 12)
HEAD_POSITION: Final = slice(12, 15)
HEAD_VELOCITY: Final = slice(15, 18)


def facing_direction(joints: np.ndarray) -> np.ndarray:
    """(..., 22, 3) canonical joints -> (..., 3) horizontal unit facing direction of the body.

    Facing = left x up, where "left" is the mean of the hip and shoulder left-right vectors.
    """
    left = (joints[..., skeleton.LEFT_HIP, :] - joints[..., skeleton.RIGHT_HIP, :]) + (
        joints[..., skeleton.LEFT_SHOULDER, :] - joints[..., skeleton.RIGHT_SHOULDER, :]
    )
    left = left - left[..., 2:3] * UP
    return normalize(np.cross(left, UP))


def estimate_hmd_alignment(head_rot: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Rig alignment A (3, 3) with R_hmd = R_head_joint @ A, estimated from data.

    head_rot: (F, 3, 3) global head-joint rotations; joints: (F, 22, 3). A's columns are the
    headset's x (forward), y (left), z (up) axes in the head joint's frame.
    """
    head_rot = np.asarray(head_rot, dtype=np.float64).reshape(-1, 3, 3)
    facing = facing_direction(np.asarray(joints, dtype=np.float64).reshape(-1, 22, 3))
    ok = np.linalg.norm(facing, axis=-1) > 0.5
    if ok.sum() == 0:
        raise ValueError("no frame with a defined facing direction")
    f_local = normalize(np.einsum("fba,fb->a", head_rot[ok], facing[ok]))
    u_local = normalize(np.einsum("fba,b->a", head_rot[ok], UP))
    u_local = normalize(u_local - (u_local @ f_local) * f_local)
    return np.stack([f_local, np.cross(u_local, f_local), u_local], axis=-1)


def hmd_rotations(head_rot: np.ndarray, alignment: np.ndarray) -> np.ndarray:
    """Headset rotations R_head_joint @ A, (..., 3, 3)."""
    return np.asarray(head_rot) @ alignment


def head_signal(positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(T, 3) headset positions (m) + (T, 3, 3) headset rotations -> (T, 18) head features."""
    positions = np.asarray(positions, dtype=np.float64)
    rotations = np.asarray(rotations, dtype=np.float64)
    t = positions.shape[0]
    out = np.empty((t, HEAD_DIM))
    out[:, HEAD_ROT6D] = matrix_to_rot6d(rotations)
    out[:, HEAD_POSITION] = positions
    out[0, HEAD_ROTVEL6D] = IDENTITY_6D
    out[0, HEAD_VELOCITY] = 0.0
    if t > 1:
        rel = np.swapaxes(rotations[:-1], -1, -2) @ rotations[1:]
        out[1:, HEAD_ROTVEL6D] = matrix_to_rot6d(rel)
        out[1:, HEAD_VELOCITY] = positions[1:] - positions[:-1]
    return out


def head_signal_from_poses(positions: np.ndarray, quats_xyzw: np.ndarray) -> np.ndarray:
    """(T, 3) positions + (T, 4) quaternions xyzw of the headset -> (T, 18)."""
    return head_signal(positions, quat_to_matrix(quats_xyzw))


def head_signal_step(
    position: np.ndarray,
    quat_xyzw: np.ndarray,
    prev_position: np.ndarray | None = None,
    prev_quat_xyzw: np.ndarray | None = None,
) -> np.ndarray:
    """One frame's 18-D head feature from this pose and the previous one (None: first frame).

    Equal to the corresponding row of :func:`head_signal_from_poses` over the whole sequence.
    Velocities are per frame: a live caller with dropped frames must resample or accept the gap.
    """
    r = quat_to_matrix(np.asarray(quat_xyzw, dtype=np.float64))
    p = np.asarray(position, dtype=np.float64)
    out = np.empty(HEAD_DIM)
    out[HEAD_ROT6D] = matrix_to_rot6d(r)
    out[HEAD_POSITION] = p
    if prev_position is None or prev_quat_xyzw is None:
        out[HEAD_ROTVEL6D] = IDENTITY_6D
        out[HEAD_VELOCITY] = 0.0
    else:
        r_prev = quat_to_matrix(np.asarray(prev_quat_xyzw, dtype=np.float64))
        out[HEAD_ROTVEL6D] = matrix_to_rot6d(r_prev.T @ r)
        out[HEAD_VELOCITY] = p - np.asarray(prev_position, dtype=np.float64)
    return out


@dataclass
class HeadSignalStream:
    """Streaming head features: feed each headset pose in order, get its 18-D vector."""

    _prev_position: np.ndarray | None = field(default=None, repr=False)
    _prev_quat: np.ndarray | None = field(default=None, repr=False)

    def update(self, position: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
        out = head_signal_step(position, quat_xyzw, self._prev_position, self._prev_quat)
        self._prev_position = np.array(position, dtype=np.float64)
        self._prev_quat = np.array(quat_xyzw, dtype=np.float64)
        return out

    def reset(self) -> None:
        self._prev_position = None
        self._prev_quat = None


def hand_signal(
    positions: np.ndarray, rotations: np.ndarray | None, hand_repr: HandRepr = "position_rot6d"
) -> np.ndarray:
    """(..., 2, 3) wrist positions + (..., 2, 3, 3) wrist rotations -> (..., 2, D), D = 9 or 3."""
    if hand_repr not in HAND_DIMS:
        raise ValueError(f"hand_repr must be one of {sorted(HAND_DIMS)}, got {hand_repr!r}")
    positions = np.asarray(positions, dtype=np.float64)
    if hand_repr == "position":
        return positions.copy()
    if rotations is None:
        raise ValueError("hand_repr 'position_rot6d' needs wrist rotations")
    return np.concatenate([positions, matrix_to_rot6d(rotations)], axis=-1)


def hands_from_joints(
    joints: np.ndarray, rotations: np.ndarray | None, hand_repr: HandRepr = "position_rot6d"
) -> np.ndarray:
    """(..., 22, 3) joints + (..., 22, 3, 3) global rotations -> (..., 2, D) hand features."""
    wrists = list(skeleton.WRISTS)
    rot = None if rotations is None else np.asarray(rotations)[..., wrists, :, :]
    return hand_signal(np.asarray(joints)[..., wrists, :], rot, hand_repr)
