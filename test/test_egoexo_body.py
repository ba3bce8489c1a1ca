"""An Ego-Exo4D-format take through `dsposer convert egoexo` and the whole graph: position-only
device hands take the position imputer, the body generator runs, and the evaluation scores the
joints its skeleton shares with the take's COCO-17 ground truth (issue 10)."""

from __future__ import annotations

import json
from pathlib import Path

from helpers.egoexo_from_bag import write_egoexo_from_bag

from dsposer_ros.bags.converters.egoexo import convert_egoexo
from dsposer_ros.demo import position_only_hands, run_demo
from dsposer_ros.resources import find_resource

SHARED = ["left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
          "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
          "right_wrist"]  # fmt: skip


def test_an_egoexo_take_gets_a_body_scored_on_the_shared_joints(tmp_path: Path) -> None:
    source = find_resource("bags/bandai_test_walk")
    files = write_egoexo_from_bag(source, tmp_path)
    bag = convert_egoexo(tmp_path / "bag", camera_pose_json=files["cam"],
                         body_json=files["body"], progress=False)  # fmt: skip
    assert position_only_hands(bag) and not position_only_hands(source)
    run_demo(bag, tmp_path / "demo", rate=0.0, mode="device")
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    body = metrics["body"]
    assert body["joints_scored"] == 12 and body["joints_scored_names"] == SHARED
    # a body per frame the imputer answered (all but the first window's warm-up frames)
    assert body["ground_truth_frames"] == 193 and body["frames_scored"] >= 170
    # the walk's real motion: a few cm (3.6 when written); axes or units gone wrong give 20+
    assert body["mpjpe_cm"] < 8.0 and body["hand_pe_cm"] < 15.0
    assert (tmp_path / "demo" / "body.png").stat().st_size > 10_000
