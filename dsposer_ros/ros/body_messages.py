"""A generated body as messages: dsposer_msgs/BodyPose, a MarkerArray skeleton, TF frames.

TF tree (REP 155 style, one tree per body id):

    world -> body_<id>            the hip midpoint, oriented as the pelvis joint
    body_<id> -> pelvis_<id>      then each joint under its skeleton parent:
    pelvis_<id> -> left_hip_<id> -> left_knee_<id> -> ...  (dsposer22 parents, skeleton.PARENTS)

Each joint frame is the joint's position and global orientation; a child's transform is relative
to its parent joint's frame, so the tree is the kinematic chain (as REP 155's URDF-based body
model gives it) and a lookup world -> <joint>_<id> gives the joint's world pose.
"""

from __future__ import annotations

import numpy as np
from dsposer_msgs.msg import BodyPose
from geometry_msgs.msg import Point, Pose, Quaternion, TransformStamped
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from dsposer_ros import skeleton
from dsposer_ros.geometry import matrix_to_quat

BONES = ColorRGBA(r=0.2, g=0.7, b=1.0, a=0.9)
JOINTS = ColorRGBA(r=1.0, g=1.0, b=1.0, a=0.9)
BONE_WIDTH_M = 0.02
JOINT_DIAMETER_M = 0.04
_PARENTS = skeleton.PARENTS


def body_frame(body_id: str) -> str:
    return f"body_{body_id}"


def joint_frame(joint: str, body_id: str) -> str:
    return f"{joint}_{body_id}"


def body_pose_msg(
    header: Header,
    body_id: str,
    joints_m: np.ndarray,
    rotations: np.ndarray,
    position_std_m: np.ndarray,
    num_samples: int,
) -> BodyPose:
    """joints (22, 3), global rotations (22, 3, 3), spread (22,) -> BodyPose."""
    # Plain floats in one go, each Pose built whole: field by field from numpy scalars costs
    # twice as much, and a 60 Hz body stream pays it for every head pose (a burst, 100 at once).
    rows = np.concatenate([joints_m, matrix_to_quat(rotations)], axis=1).tolist()
    return BodyPose(
        header=header,
        body_id=body_id,
        skeleton=skeleton.SKELETON_NAME,
        joint_names=list(skeleton.JOINT_NAMES),
        poses=[
            Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))
            for x, y, z, qx, qy, qz, qw in rows
        ],
        position_std=np.asarray(position_std_m, np.float64).tolist(),
        num_samples=int(num_samples),
    )


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def body_markers(header: Header, body_id: str, joints_m: np.ndarray) -> MarkerArray:
    """Bones as one LINE_LIST (parent -> child) and joints as one SPHERE_LIST, in header's frame."""
    bones = Marker(header=header, ns=f"body_{body_id}_bones", id=0, type=Marker.LINE_LIST)
    bones.action = Marker.ADD
    bones.pose.orientation.w = 1.0
    bones.scale.x = BONE_WIDTH_M
    bones.color = BONES
    for j in range(1, skeleton.NUM_JOINTS):
        bones.points += [_point(joints_m[_PARENTS[j]]), _point(joints_m[j])]
    spheres = Marker(header=header, ns=f"body_{body_id}_joints", id=0, type=Marker.SPHERE_LIST)
    spheres.action = Marker.ADD
    spheres.pose.orientation.w = 1.0
    spheres.scale.x = spheres.scale.y = spheres.scale.z = JOINT_DIAMETER_M
    spheres.color = JOINTS
    spheres.points = [_point(p) for p in joints_m]
    return MarkerArray(markers=[bones, spheres])


def _transform(
    header: Header, parent: str, child: str, position: np.ndarray, quat_xyzw: np.ndarray
) -> TransformStamped:
    t = TransformStamped()
    t.header.stamp = header.stamp
    t.header.frame_id = parent
    t.child_frame_id = child
    tr, r = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in position)
    r.x, r.y, r.z, r.w = (float(v) for v in quat_xyzw)
    return t


def body_transforms(
    header: Header, body_id: str, joints_m: np.ndarray, rotations: np.ndarray
) -> TFMessage:
    """The tree of the module docstring; header.frame_id is the world frame."""
    hips = 0.5 * (joints_m[skeleton.LEFT_HIP] + joints_m[skeleton.RIGHT_HIP])
    root_rot = rotations[skeleton.PELVIS]
    # every parent frame at once (index 0: the root body_<id> at the hips), then one quaternion
    # conversion for the whole tree: per-joint numpy calls cost 7 ms a body, at 60 Hz 0.4 cores
    parent_pos = np.concatenate([hips[None], joints_m])[_PARENT_ROWS]
    parent_rot = np.concatenate([root_rot[None], rotations])[_PARENT_ROWS]
    local_pos = np.einsum("jba,jb->ja", parent_rot, joints_m - parent_pos)
    local_rot = np.swapaxes(parent_rot, -1, -2) @ rotations
    quats = matrix_to_quat(np.concatenate([root_rot[None], local_rot]))
    positions = np.concatenate([hips[None], local_pos])
    root = body_frame(body_id)
    names = [root, *(joint_frame(n, body_id) for n in skeleton.JOINT_NAMES)]
    parents = [header.frame_id, *(names[r] for r in _PARENT_ROWS)]
    return TFMessage(transforms=[
        _transform(header, parent, child, pos, q)
        for parent, child, pos, q in zip(parents, names, positions, quats, strict=True)
    ])  # fmt: skip


# Row of each joint's parent frame in [root, joint 0, joint 1, ...]: the root for the pelvis.
_PARENT_ROWS = np.array([0 if p < 0 else p + 1 for p in _PARENTS])
