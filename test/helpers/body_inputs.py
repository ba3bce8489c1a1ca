"""The body generator's inputs from a bundled bag: its head poses (at 30 Hz, or 60 Hz with a pose
between each two) and the imputed windows the imputation node would publish (same code:
SlidingWindow + the committed imputer, on the bag's simulated-FoV hands)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from dsposer_msgs.msg import ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped

from dsposer_ros.bags.io import BagReader
from dsposer_ros.inference.frame_sync import Frame, SlidingWindow
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import (
    hand_observations_to_numpy,
    imputed_trajectory_msg,
    numpy_to_pose,
    pose_to_numpy,
    stamp_ns,
    to_stamp,
)


@dataclass
class BodyInputs:
    heads: list[PoseStamped]  # in stamp order
    windows: dict[int, ImputedHandTrajectory]  # index in heads after which each is sent
    ground_truth: dict[int, np.ndarray]  # stamp -> (22, 3) joints


def pose_msg(stamp: int, position: np.ndarray, quat: np.ndarray) -> PoseStamped:
    msg = PoseStamped(pose=numpy_to_pose(position, quat))
    msg.header.stamp = to_stamp(stamp)
    msg.header.frame_id = "world"
    return msg


def body_inputs(bag: Path, frames: int | None = None, head_rate_hz: int = 30) -> BodyInputs:
    imputer = HandTrajectoryImputer.from_directory(find_resource("models/hand_imputer"), threads=1)
    d = imputer.hand_dimensions
    heads, hands, truth = [], [], {}
    with BagReader(bag) as reader:
        for m, msg in reader.decoded(["/hmd/pose", "/hands/device", "/ground_truth/body"]):
            stamp = stamp_ns(msg.header.stamp)
            if m.topic == "/hmd/pose":
                heads.append((stamp, *pose_to_numpy(msg.pose)))
            elif m.topic == "/hands/device":
                hands.append(hand_observations_to_numpy(msg, d)[:2])
            else:
                truth[stamp] = np.array([pose_to_numpy(p)[0] for p in msg.poses])
    heads, hands = heads[:frames], hands[:frames]
    sliding = SlidingWindow(imputer.window, 20, d, 10)
    out = BodyInputs([], {}, truth)
    for i, ((stamp, position, quat), (visible, vectors)) in enumerate(
        zip(heads, hands, strict=True)
    ):
        if head_rate_hz == 60 and i > 0:
            s0, p0, q0 = heads[i - 1]
            q = q0 + quat if np.dot(q0, quat) >= 0 else q0 - quat
            out.heads.append(
                pose_msg((s0 + stamp) // 2, (p0 + position) / 2, q / np.linalg.norm(q))
            )
        out.heads.append(pose_msg(stamp, position, quat))
        sliding.push(Frame(stamp, position, quat / np.linalg.norm(quat), vectors, visible))
        if sliding.due():
            stamps, head, hand_in, vis = sliding.arrays()
            r = imputer.impute(head, hand_in, vis)
            out.windows[len(out.heads) - 1] = imputed_trajectory_msg(
                stamps, r.mean, r.aleatoric, r.epistemic, r.observed, frame_id="world",
                representation=imputer.hand_representation,
                dimension_names=imputer.dimension_names, ensemble_size=imputer.ensemble_size,
            )  # fmt: skip
    return out
