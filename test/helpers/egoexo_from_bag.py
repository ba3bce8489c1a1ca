"""An Ego-Exo4D-format take (camera_pose.json, body.json) made from a bundled bag's real motion:
the Aria camera where the bag's headset is, and the COCO-17 joints the ground truth has (the 12
shared with dsposer22 as they are; nose, eyes and ears placed on the head), so `dsposer convert
egoexo` and the graph see the format users bring, on motion with a known answer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dsposer_ros.bags.io import BagReader
from dsposer_ros.data.egoexo import COCO17, OPTICAL_TO_HMD
from dsposer_ros.geometry import quat_to_matrix

# head-frame offsets (x forward, y left, z up) of the face points from the head joint
FACE = {"nose": (0.10, 0.0, -0.02), "left_eye": (0.08, 0.03, 0.02),
        "right_eye": (0.08, -0.03, 0.02), "left_ear": (0.0, 0.08, 0.0),
        "right_ear": (0.0, -0.08, 0.0)}  # fmt: skip


def write_egoexo_from_bag(bag: Path, out_dir: Path, frames: int | None = None) -> dict[str, Path]:
    heads, bodies = [], []
    with BagReader(bag) as reader:
        for m, msg in reader.decoded(["/hmd/pose", "/ground_truth/body"]):
            if m.topic == "/hmd/pose":
                p, q = msg.pose.position, msg.pose.orientation
                heads.append((np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])))
            else:
                bodies.append({n: np.array([a.position.x, a.position.y, a.position.z])
                               for n, a in zip(msg.joint_names, msg.poses, strict=True)})
    n = min(len(heads), len(bodies)) if frames is None else frames
    k = [[600.0, 0, 704], [0, 600, 704], [0, 0, 1]]
    extrinsics, body = {}, {}
    for f in range(n):
        centre, quat = heads[f]
        r_hmd = quat_to_matrix(quat)
        r_cam = r_hmd @ OPTICAL_TO_HMD.T  # the converter turns it back: R_hmd = R_cam @ M
        extrinsics[str(f)] = np.concatenate([r_cam.T, (-r_cam.T @ centre)[:, None]], 1).tolist()
        joints = dict(bodies[f])
        for name, offset in FACE.items():
            joints[name] = joints["head"] + r_hmd @ np.array(offset)
        body[str(f)] = [{"annotation3D": {
            name.replace("_", "-"): dict(zip("xyz", map(float, joints[name]), strict=True))
            for name in COCO17}, "annotation2D": {}}]  # fmt: skip
    paths = {"cam": out_dir / "camera_pose.json", "body": out_dir / "body.json"}
    paths["cam"].write_text(json.dumps(
        {"aria01": {"camera_intrinsics": k, "camera_extrinsics": extrinsics}}))
    paths["body"].write_text(json.dumps(body))
    return paths
