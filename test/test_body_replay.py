"""A bag replayed through the whole graph in separate processes gives a body for every frame the
imputer answers, stamps that line up, bytes a second reader decodes, and exactly what the same
code computes offline from the same recorded inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from dsposer_ros import skeleton
from dsposer_ros.bags.io import BagReader
from dsposer_ros.demo import run_demo
from dsposer_ros.inference.body_generator import (
    default_offsets,
    generator_options,
    load_with_options,
)
from dsposer_ros.inference.body_stream import BodyStream, HeadPose, ImputedWindow
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import imputed_trajectory_to_numpy, pose_to_numpy, stamp_ns


def node_params() -> dict:
    config = yaml.safe_load(find_resource("config/body_generator.yaml").read_text())
    return config["/**"]["ros__parameters"]


def generator_dir() -> Path:
    return find_resource(f"models/{node_params()['model']}")


@pytest.fixture(scope="module")
def replay(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("body_replay")
    run_demo(bag=find_resource("bags/bandai_test_walk"), out_dir=out, rate=0.0)
    return out


def _recorded(bag: Path) -> tuple[list, list, dict]:
    heads, windows, bodies = [], [], {}
    with BagReader(bag) as reader:
        for m, msg in reader.decoded(["/hmd/pose", "/hands/imputed", "/body/pose"]):
            if m.topic == "/hmd/pose":
                heads.append(HeadPose(stamp_ns(msg.header.stamp), *pose_to_numpy(msg.pose)))
            elif m.topic == "/hands/imputed":
                windows.append(imputed_trajectory_to_numpy(msg))
            else:
                joints = np.array([pose_to_numpy(p)[0] for p in msg.poses])
                bodies[stamp_ns(msg.header.stamp)] = (list(msg.joint_names), joints)
    return heads, windows, bodies


def test_a_body_for_every_imputed_frame_with_its_head_stamp(replay: Path) -> None:
    metrics = json.loads((replay / "metrics.json").read_text())
    heads, windows, bodies = _recorded(replay / "recorded")
    imputed = {int(s) for w in windows for s in w["stamps_ns"]}
    assert set(bodies) == imputed  # every frame the imputer answered, nothing else
    assert set(bodies) <= {h.stamp_ns for h in heads}
    assert metrics["body"]["bodies_published"] == len(bodies) == len(imputed)
    names, joints = next(iter(bodies.values()))
    assert names == list(skeleton.JOINT_NAMES) and joints.shape == (22, 3)
    # a real model on real motion: far from nothing, not a number tuned to this bag
    assert 0 < metrics["body"]["mpjpe_cm"] < 15
    assert (replay / "body.png").stat().st_size > 10_000
    assert (replay / "body.gif").stat().st_size > 10_000


def test_a_second_reader_decodes_the_same_bodies(replay: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    _, _, bodies = _recorded(replay / "recorded")
    (path,) = (replay / "recorded").glob("*.mcap")
    seen = 0
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/body/pose"]):
            assert channel.message_encoding == "cdr"
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            joints = np.array([[p.position.x, p.position.y, p.position.z] for p in msg.poses])
            assert np.array_equal(joints, bodies[stamp][1])
            seen += 1
    assert seen == len(bodies)


def test_the_graph_computes_what_the_same_code_computes_offline(replay: Path) -> None:
    """The node's stream (inference/body_stream.py) on the recorded head poses and windows, in
    the order the node met them (a window once the head stream passed its newest frame)."""
    heads, windows, bodies = _recorded(replay / "recorded")
    # the generator as the node's config file sets it up (the demo runs that config)
    generator, _ = load_with_options(generator_dir(), 1, generator_options(node_params()))
    stream = BodyStream(generator, default_offsets(generator.meta), blend_frames=5,
                        rng=np.random.default_rng(0))  # fmt: skip
    offline = {}
    pending = list(windows)
    for head in heads:
        for body in stream.add_head(head).bodies:
            offline[body.stamp_ns] = body.joints_m
        while pending and pending[0]["stamps_ns"][-1] <= head.stamp_ns:
            w = pending.pop(0)
            hands = ImputedHands(w["mean"], w["aleatoric"], w["epistemic"], w["observed"])
            for body in stream.add_window(ImputedWindow(w["stamps_ns"], hands)).bodies:
                offline[body.stamp_ns] = body.joints_m
    assert set(offline) == set(bodies)
    worst = max(np.abs(offline[s] - bodies[s][1]).max() for s in bodies)
    assert worst < 1e-5, f"offline and graph differ by {worst} m"


def test_the_recorded_bag_holds_what_foxglove_draws(replay: Path) -> None:
    """The demo's bag carries the skeleton markers and the REP 155 TF tree the shipped layout
    shows, one of each per body, in the world frame."""
    _, _, bodies = _recorded(replay / "recorded")
    markers: dict[int, list] = {}
    tf_children: dict[int, set[str]] = {}
    with BagReader(replay / "recorded") as reader:
        for m, msg in reader.decoded(["/body/markers", "/tf"]):
            if m.topic == "/body/markers":
                for marker in msg.markers:
                    assert marker.header.frame_id == "world"
                    markers.setdefault(stamp_ns(marker.header.stamp), []).append(marker)
            else:
                for t in msg.transforms:
                    tf_children.setdefault(stamp_ns(t.header.stamp), set()).add(t.child_frame_id)
    assert set(markers) == set(bodies)
    assert set(bodies) <= set(tf_children)
    frames = next(iter(tf_children.values()))
    assert len(frames) == 1 + skeleton.NUM_JOINTS  # body_<id> and every joint under it
    assert any(f.startswith("body_") for f in frames)
    assert all(np.isfinite([p.x for k in v for p in k.points]).all() for v in markers.values())
