"""Body windows as the body generator sees them: local 6D rotations + root motion relative to the
headset, and forward kinematics back to joint positions (numpy only; training and inference).

Per frame the body vector is BODY_DIM = 22 * 6 = 132 values, the 6D rotation of each joint j
(row-major (22, 6)): joint 0 (pelvis) its rotation in the canonical frame, joints 1..21 their
local rotation R_parent^T R_j. The canonical frame is the imputer's
(dsposer_ros/inference/hand_window.py): axes turned by the headset's yaw at the window's newest
frame (origin at the headset's x, y there, z = 0). So a window does not depend on where the wearer
stands or faces, and every joint frame exists for TF once mapped back.

Root motion relative to the headset: the pelvis position is not coded. The chain pelvis -> spine ->
chest -> upper chest -> neck -> head is rigid given the rotations and the bones, so the pelvis
follows from the headset position of each frame: FK from a pelvis at the origin, then every joint
is shifted so that the FK head lands on the headset (the head joint). This is how AvatarPoser,
AGRoL and BoDiffusion place the body (they predict rotations only); the headset position is the
input the generator always has.

Bone offsets (22, 3) are the wearer's skeleton: offset_j = R_parent^T (p_j - p_parent), constant
over time on a rigid rig (offset 0 is unused). FK takes them as an input, as AvatarPoser and AGRoL
take the subject's SMPL shape: the generator predicts the pose, not the bone lengths.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import matrix_to_rot6d, rot6d_to_matrix, yaw_matrix
from dsposer_ros.inference.hand_window import CanonicalFrame, canonical_frame

BODY_DIM: Final = skeleton.NUM_JOINTS * 6
HEAD_POSITION: Final = slice(12, 15)  # headset position (m) in the head features
_PARENTS: Final = skeleton.parents_array()


def local_rotations(global_rot: np.ndarray) -> np.ndarray:
    """Global joint rotations (..., 22, 3, 3) -> local ones (root keeps its global rotation)."""
    out = np.array(global_rot, dtype=np.float64, copy=True)
    parent_rot = global_rot[..., _PARENTS[1:], :, :]
    out[..., 1:, :, :] = np.swapaxes(parent_rot, -1, -2) @ global_rot[..., 1:, :, :]
    return out


def bone_offsets(joints: np.ndarray, global_rot: np.ndarray) -> np.ndarray:
    """Bone offsets (..., 22, 3) in each parent's frame, averaged over the frame axis -3.

    joints (..., F, 22, 3) m, global_rot (..., F, 22, 3, 3). Offset 0 is zero.
    """
    rel = joints[..., 1:, :] - joints[..., _PARENTS[1:], :]
    parent_rot = np.asarray(global_rot, dtype=np.float64)[..., _PARENTS[1:], :, :]
    local = np.einsum("...jba,...jb->...ja", parent_rot, rel).mean(axis=-3)
    zero = np.zeros((*local.shape[:-2], 1, 3))
    return np.concatenate([zero, local], axis=-2)


def forward_kinematics(
    rot: np.ndarray, root_m: np.ndarray, offsets_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (..., 22, 3) and global rotations (..., 22, 3, 3) from local rotations.

    rot (..., 22, 3, 3) as in the body vector (root: its own rotation; others: local), root_m
    (..., 3), offsets_m broadcastable to (..., 22, 3).
    """
    offsets = np.broadcast_to(offsets_m, (*rot.shape[:-3], skeleton.NUM_JOINTS, 3))
    glob = [rot[..., 0, :, :]]
    pos = [np.asarray(root_m, dtype=np.float64)]
    for j in range(1, skeleton.NUM_JOINTS):
        p = int(_PARENTS[j])
        glob.append(glob[p] @ rot[..., j, :, :])
        pos.append(pos[p] + np.einsum("...ab,...b->...a", glob[p], offsets[..., j, :]))
    return np.stack(pos, axis=-2), np.stack(glob, axis=-3)


@dataclass(frozen=True)
class BodyWindows:
    """Body vectors of windows with what it takes to map them back to the world.

    body: (..., T, 132) float32 (layout in the module docstring); offsets_m: (..., 22, 3);
    frame: the canonical frame of each window (origin (..., 3), yaw (...,)); head_m (..., T, 3):
    the headset (head joint) position of each frame in the world.
    """

    body: np.ndarray
    offsets_m: np.ndarray
    frame: CanonicalFrame
    head_m: np.ndarray


def _rotate_z(yaw: np.ndarray) -> np.ndarray:
    return yaw_matrix(np.asarray(yaw, dtype=np.float64))


def encode_body(joints: np.ndarray, joint_rot6d: np.ndarray, head: np.ndarray) -> BodyWindows:
    """World-frame windows -> body vectors in each window's canonical frame.

    joints (..., T, 22, 3) m, joint_rot6d (..., T, 22, 6) global rotations, head (..., T, 18)
    headset features (signals.tracking.head_signal), all as dsposer_ros.data.windows gives them.
    """
    if joints.shape[-2:] != (skeleton.NUM_JOINTS, 3) or joint_rot6d.shape[-1] != 6:
        raise DataError(
            f"expected joints (..., T, 22, 3), rot6d (..., T, 22, 6); got "
            f"{joints.shape}, {joint_rot6d.shape}"
        )
    frame = canonical_frame(np.asarray(head, dtype=np.float64))
    to_canon = np.swapaxes(_rotate_z(frame.yaw_rad), -1, -2)[..., None, :, :]  # (..., 1, 3, 3)
    glob = rot6d_to_matrix(joint_rot6d)
    local = local_rotations(glob)
    local[..., 0, :, :] = to_canon @ glob[..., 0, :, :]
    body = matrix_to_rot6d(local).reshape(*local.shape[:-3], BODY_DIM).astype(np.float32)
    head_m = np.asarray(head, dtype=np.float64)[..., HEAD_POSITION]
    return BodyWindows(body, bone_offsets(joints, glob), frame, head_m)


def decode_body(
    body: np.ndarray,
    offsets_m: np.ndarray,
    frame: CanonicalFrame | None = None,
    head_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Body vectors (..., T, 132) -> joint positions (..., T, 22, 3) m and global rotations
    (..., T, 22, 3, 3).

    offsets_m (..., 22, 3) per window. With the window's frame and headset positions head_m
    (..., T, 3), in the world with the head joint on the headset; without, in the canonical axes
    with the pelvis at the origin.
    """
    if body.shape[-1] != BODY_DIM:
        raise DataError(f"body vectors must have {BODY_DIM} values, got shape {body.shape}")
    rot = rot6d_to_matrix(body.reshape(*body.shape[:-1], skeleton.NUM_JOINTS, 6))
    pos, glob = forward_kinematics(rot, np.zeros((*body.shape[:-1], 3)), offsets_m[..., None, :, :])
    if frame is None or head_m is None:
        return pos, glob
    to_world = _rotate_z(frame.yaw_rad)[..., None, None, :, :]  # (..., 1, 1, 3, 3)
    pos = np.einsum("...ab,...b->...a", to_world, pos)
    pos = pos - pos[..., skeleton.HEAD : skeleton.HEAD + 1, :] + head_m[..., None, :]
    return pos, to_world @ glob
