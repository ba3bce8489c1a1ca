"""The body generator's inputs from a bundled bag as messages: its head poses (30 Hz, or 60 Hz with
a pose between each two) and the imputed windows the imputation node would publish
(bench_body_stream.stream_inputs: SlidingWindow + the committed imputer)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from dsposer_msgs.msg import ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped

from dsposer_ros.evaluation.bench_body_stream import stream_inputs
from dsposer_ros.ros.conversions import imputed_trajectory_msg, numpy_to_pose, to_stamp


@dataclass
class BodyInputs:
    heads: list[PoseStamped]  # in stamp order
    windows: dict[int, ImputedHandTrajectory]  # index in heads after which each is sent
    ground_truth: dict[int, np.ndarray]  # stamp -> (22, 3) joints


def body_inputs(bag: Path, frames: int | None = None, head_rate_hz: int = 30,
                stride: int = 20) -> BodyInputs:  # fmt: skip
    inputs = stream_inputs(bag, frames, head_rate_hz, stride)
    heads = []
    for pose in inputs.heads:
        msg = PoseStamped(pose=numpy_to_pose(pose.position, pose.quat_xyzw))
        msg.header.stamp = to_stamp(pose.stamp_ns)
        msg.header.frame_id = "world"
        heads.append(msg)
    windows = {
        i: imputed_trajectory_msg(
            w.stamps_ns,
            w.hands.mean,
            w.hands.aleatoric,
            w.hands.epistemic,
            w.hands.observed,
            frame_id="world",
            representation=inputs.representation,
            dimension_names=inputs.dimension_names,
            ensemble_size=inputs.ensemble_size,
        )
        for i, w in inputs.windows.items()
    }
    return BodyInputs(heads, windows, inputs.ground_truth)
