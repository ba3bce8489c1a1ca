"""Small input files in the documented AMASS and Ego-Exo4D formats (both licence-gated, so tests
write their own) and bag reading for the converter tests."""

import csv
import json
from pathlib import Path

import numpy as np

from dsposer_ros.bags.io import BagReader
from dsposer_ros.data.egoexo import COCO17, HAND21
from dsposer_ros.geometry import matrix_to_quat

SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


def read_bag(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with BagReader(path) as r:
        for bm, msg in r.decoded():
            out.setdefault(bm.topic, []).append((bm.log_time_ns, msg))
    return out


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def write_tiny_smpl(path: Path, num_joints: int = 24) -> np.ndarray:
    """One vertex per joint, J_regressor = identity, one shape direction lifting everything."""
    rng = np.random.default_rng(0)
    rest = rng.normal(scale=0.3, size=(num_joints, 3))
    shapedirs = np.zeros((num_joints, 3, 2))
    shapedirs[:, 2, 0] = 0.1
    kintree = np.stack([np.array(SMPL_PARENTS[:num_joints]), np.arange(num_joints)])
    kintree[0, 0] = 4294967295 % (2**31)  # SMPL stores the root's parent as uint32 max
    np.savez(
        path,
        v_template=rest,
        J_regressor=np.eye(num_joints),
        kintree_table=kintree,
        shapedirs=shapedirs,
        weights=np.eye(num_joints),
        f=np.zeros((0, 3), np.int64),
    )
    return rest


def write_egoexo(tmp_path: Path, frames: int = 6) -> dict[str, Path]:
    """Tiny files in the Ego-Exo4D formats: a wearer standing at (1, 2, 1.5) looking along +x."""
    r_cam = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # optical axes in world: x->-y, z->+x
    centre = np.array([1.0, 2.0, 1.5])
    ext = np.concatenate([r_cam.T, (-r_cam.T @ centre)[:, None]], axis=1)
    k = [[150.0, 0, 200], [0, 150, 200], [0, 0, 1]]
    cams = {
        "aria01": {
            "camera_intrinsics": k,
            "camera_extrinsics": {str(f): ext.tolist() for f in range(frames)},
        },
        "cam01": {"camera_intrinsics": k, "camera_extrinsics": {"0": ext.tolist()}},
    }
    body, hands = {}, {}
    for f in range(frames):
        joints = {
            name.replace("_", "-"): {"x": 1.0 + 0.01 * i, "y": 2.0, "z": 1.0}
            for i, name in enumerate(COCO17)
            if not (f == 1 and name == "nose")
        }
        body[str(f)] = [{"annotation3D": joints, "annotation2D": {}}]
        if f % 2 == 0:  # hands annotated on even frames only, right hand in front of the face
            pts = {}
            for side, y in (("left", 2.3), ("right", 2.0)):
                for j, name in enumerate(HAND21):
                    pts[f"{side}_{name}"] = {"x": 1.5 + 0.001 * j, "y": y, "z": 1.45}
            hands[str(f)] = [{"annotation3D": pts}]
    paths = {
        "cam": tmp_path / "camera_pose.json",
        "body": tmp_path / "body.json",
        "hand": tmp_path / "hand.json",
        "traj": tmp_path / "closed_loop_trajectory.csv",
    }
    paths["cam"].write_text(json.dumps(cams))
    paths["body"].write_text(json.dumps(body))
    paths["hand"].write_text(json.dumps(hands))
    cols = [
        "graph_uid",
        "tracking_timestamp_us",
        "utc_timestamp_ns",
        "tx_world_device",
        "ty_world_device",
        "tz_world_device",
        "qx_world_device",
        "qy_world_device",
        "qz_world_device",
        "qw_world_device",
        "device_linear_velocity_x_device",
        "device_linear_velocity_y_device",
        "device_linear_velocity_z_device",
        "angular_velocity_x_device",
        "angular_velocity_y_device",
        "angular_velocity_z_device",
        "gravity_x_world",
        "gravity_y_world",
        "gravity_z_world",
        "quality_score",
    ]
    q = matrix_to_quat(r_cam)
    with paths["traj"].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(250):  # 1 kHz for 0.25 s, at rest, turning about the optical y (down) axis
            w.writerow(["g", 1000 + 1000 * i, 0, *centre, *q, 0, 0, 0, 0, 0.2, 0, 0, 0, -9.81, 1])
    return paths
