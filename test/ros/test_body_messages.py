"""Body messages: BodyPose layout, skeleton markers, a TF tree that composes back to the joints."""

from __future__ import annotations

import numpy as np
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from dsposer_ros import skeleton
from dsposer_ros.geometry import axis_angle_to_matrix, quat_to_matrix
from dsposer_ros.ros.body_messages import body_markers, body_pose_msg, body_transforms
from dsposer_ros.ros.conversions import pose_to_numpy, to_stamp


def a_body() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    rotations = axis_angle_to_matrix(rng.normal(0, 0.8, (skeleton.NUM_JOINTS, 3)))
    joints = rng.normal(0, 0.5, (skeleton.NUM_JOINTS, 3)) + np.array([1.0, 2.0, 1.0])
    return joints, rotations


def test_body_pose_carries_every_joint_in_order() -> None:
    joints, rotations = a_body()
    header = Header(stamp=to_stamp(5), frame_id="world")
    msg = body_pose_msg(header, "wearer", joints, rotations, np.full(22, 0.01), 4)
    assert msg.joint_names == list(skeleton.JOINT_NAMES) and msg.skeleton == "dsposer22"
    assert msg.body_id == "wearer" and msg.num_samples == 4 and len(msg.position_std) == 22
    for j, pose in enumerate(msg.poses):
        p, q = pose_to_numpy(pose)
        assert np.allclose(p, joints[j]) and np.allclose(quat_to_matrix(q), rotations[j])


def test_markers_are_bones_and_joints() -> None:
    joints, _ = a_body()
    markers = body_markers(Header(frame_id="world"), "wearer", joints).markers
    bones, spheres = markers
    assert bones.type == Marker.LINE_LIST and len(bones.points) == 2 * 21
    assert spheres.type == Marker.SPHERE_LIST and len(spheres.points) == 22
    assert all(m.header.frame_id == "world" for m in markers)


def test_tf_tree_composes_back_to_the_world_poses() -> None:
    joints, rotations = a_body()
    tf = body_transforms(Header(stamp=to_stamp(7), frame_id="world"), "wearer", joints, rotations)
    world = {"world": (np.zeros(3), np.eye(3))}
    parents = {}
    for t in tf.transforms:  # parents come before children
        tr, r = t.transform.translation, t.transform.rotation
        p_parent, r_parent = world[t.header.frame_id]
        local_r = quat_to_matrix(np.array([r.x, r.y, r.z, r.w]))
        world[t.child_frame_id] = (p_parent + r_parent @ np.array([tr.x, tr.y, tr.z]),
                                   r_parent @ local_r)  # fmt: skip
        parents[t.child_frame_id] = t.header.frame_id
        assert t.header.stamp.nanosec == 7
    assert parents["body_wearer"] == "world" and parents["pelvis_wearer"] == "body_wearer"
    assert parents["left_knee_wearer"] == "left_hip_wearer"
    hips = 0.5 * (joints[skeleton.LEFT_HIP] + joints[skeleton.RIGHT_HIP])
    assert np.allclose(world["body_wearer"][0], hips)
    for j, name in enumerate(skeleton.JOINT_NAMES):
        p, r = world[f"{name}_wearer"]
        assert np.allclose(p, joints[j]) and np.allclose(r, rotations[j], atol=1e-9)
