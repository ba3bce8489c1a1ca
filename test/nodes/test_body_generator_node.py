"""The body generator node across processes: a body per head pose from a bundled bag's head poses
and imputed windows (30 and 60 Hz), markers and TF, bad input, a missing model."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from dsposer_msgs.msg import BodyPose, ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from helpers.body_inputs import BodyInputs, body_inputs
from helpers.ros_probe import Probe, diagnostics_of, level, values
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from dsposer_ros import skeleton
from dsposer_ros.errors import DsposerError
from dsposer_ros.launching import ProcessGraph
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import pose_to_numpy, stamp_ns

NODE = "/body_generator"


@pytest.fixture(scope="module")
def body_model() -> Path:
    """DSPOSER_BODY_MODEL, else the bundled diffusion model, else the regression baseline."""
    if os.environ.get("DSPOSER_BODY_MODEL"):
        return Path(os.environ["DSPOSER_BODY_MODEL"])
    for name in ("body_generator", "body_regressor"):
        try:
            return find_resource(f"models/{name}")
        except DsposerError:
            continue
    pytest.skip("no body generator model committed yet")


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    parents = np.array(skeleton.PARENTS[1:])
    return np.linalg.norm(joints[..., 1:, :] - joints[..., parents, :], axis=-1)


def replay(probe: Probe, inputs: BodyInputs, bodies: list, expected: int, log) -> None:
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    windows = probe.publisher(ImputedHandTrajectory, "/hands/imputed")
    assert probe.wait_for_subscribers(), log()
    for i, head in enumerate(inputs.heads):
        heads.publish(head)
        if i in inputs.windows:
            windows.publish(inputs.windows[i])
        probe.spin_for(0.003)
    assert probe.spin_until(lambda: len(bodies) >= expected, 30), (len(bodies), log())
    probe.spin_for(0.3)


def start(graph: ProcessGraph, model: Path, **params: object) -> object:
    return graph.start("body_generator", {"model_dir": str(model), "retry_configure_s": 0.5,
                                          **params})  # fmt: skip


def test_a_body_for_every_head_pose_of_a_bag(tmp_path, rclpy_context, body_model) -> None:
    inputs = body_inputs(find_resource("bags/bandai_test_walk"))
    probe = Probe(rclpy_context)
    bodies = probe.collect(BodyPose, "/body/pose")
    markers = probe.collect(MarkerArray, "/body/markers")
    tf = probe.collect(TFMessage, "/tf")
    diags = probe.collect(DiagnosticArray, "/diagnostics", wait=False)
    last_window = max(inputs.windows)  # bodies up to the newest window's last frame
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start(graph, body_model)
        replay(probe, inputs, bodies, last_window + 1, node.log)
        probe.spin_until(
            lambda: any(values(s).get("bodies published") == str(len(bodies))
                        for s in diagnostics_of(diags, NODE)), 5,
        )  # fmt: skip
        assert node.popen.poll() is None
    heads = inputs.heads[: last_window + 1]
    assert [stamp_ns(b.header.stamp) for b in bodies] == [stamp_ns(h.header.stamp) for h in heads]
    offsets = np.asarray(json.loads((body_model / "body_generator.json").read_text())
                         ["default_offsets_m"])  # fmt: skip
    errors = []
    for body, head in zip(bodies, heads, strict=True):
        assert body.joint_names == list(skeleton.JOINT_NAMES) and body.skeleton == "dsposer22"
        assert body.header.frame_id == "world" and len(body.position_std) == 22
        joints = np.array([pose_to_numpy(p)[0] for p in body.poses])
        assert np.allclose(joints[skeleton.HEAD], pose_to_numpy(head.pose)[0], atol=1e-5)
        assert np.allclose(bone_lengths(joints), np.linalg.norm(offsets[1:], axis=-1), atol=1e-4)
        truth = inputs.ground_truth[stamp_ns(body.header.stamp)]
        errors.append(np.linalg.norm(joints - truth, axis=-1).mean())
    assert np.mean(errors) < 0.15, np.mean(errors)  # a body, where the wearer is
    assert len(markers) == len(bodies)
    assert {m.ns for m in markers[-1].markers} == {"body_wearer_bones", "body_wearer_joints"}
    frames = {t.child_frame_id: t.header.frame_id for t in tf[-1].transforms}
    assert frames["body_wearer"] == "world" and frames["head_wearer"] == "neck_wearer"
    assert len(frames) == 23
    status = next(s for s in diagnostics_of(diags, NODE)
                  if values(s).get("bodies published") == str(len(bodies)))  # fmt: skip
    assert level(status) == 0, status.message
    shown = values(status)
    assert shown["bodies published"] == str(len(bodies)) and "generation latency (ms)" in shown
    assert "border jump (cm) p50 / p95 / max" in shown
    print("node latency (ms) /body/pose:", shown.get("latency (ms) /body/pose"),
          "| generation:", shown["generation latency (ms)"],
          "| border jump:", shown["border jump (cm) p50 / p95 / max"],
          "| inside jump:", shown.get("inside jump (cm) p50 / p95 / max"))  # fmt: skip


def test_60_hz_head_input_and_a_bad_window(tmp_path, rclpy_context, body_model) -> None:
    inputs = body_inputs(find_resource("bags/bandai_test_walk"), frames=80, head_rate_hz=60)
    first = min(inputs.windows)
    bad = inputs.windows[first]
    nan_window = ImputedHandTrajectory()
    nan_window.header, nan_window.stamps = bad.header, bad.stamps
    nan_window.hand_dimensions, nan_window.observed = bad.hand_dimensions, bad.observed
    nan_window.mean = [float("nan")] * len(bad.mean)
    nan_window.aleatoric_variance = bad.aleatoric_variance
    nan_window.epistemic_variance = bad.epistemic_variance
    short = ImputedHandTrajectory(header=bad.header, stamps=bad.stamps, hand_dimensions=9,
                                  mean=[0.0] * 7)  # fmt: skip
    probe = Probe(rclpy_context)
    windows = probe.publisher(ImputedHandTrajectory, "/hands/imputed")
    bodies = probe.collect(BodyPose, "/body/pose")
    diags = probe.collect(DiagnosticArray, "/diagnostics", wait=False)
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start(graph, body_model)
        inputs.windows[first - 1] = nan_window  # before the good one, same frames
        inputs.windows[first - 2] = short
        replay(probe, inputs, bodies, max(inputs.windows) + 1, node.log)
        probe.spin_until(
            lambda: any("dropped: window not finite" in values(s)
                        for s in diagnostics_of(diags, NODE)), 3,
        )  # fmt: skip
        assert node.popen.poll() is None
        del windows
    stamps = [stamp_ns(b.header.stamp) for b in bodies]
    heads = [stamp_ns(h.header.stamp) for h in inputs.heads]
    assert stamps == heads[: max(inputs.windows) + 1]  # every 60 Hz head pose, in order
    shown = {k for s in diagnostics_of(diags, NODE) for k in values(s)}
    assert {"dropped: window not finite", "dropped: malformed window (array sizes)"} <= shown
    assert "Traceback" not in node.log()


def test_90_hz_head_input_gets_a_body_per_head_pose(tmp_path, rclpy_context, body_model) -> None:
    """Three head poses per model frame (a 90 Hz headset): each gets its own body, in order,
    the ones between model frames carried with the head (config/body_generator.yaml)."""
    inputs = body_inputs(find_resource("bags/bandai_test_walk"), frames=60, head_rate_hz=90)
    heads = [stamp_ns(h.header.stamp) for h in inputs.heads]
    assert len(heads) == 3 * 60 - 2 and np.all(np.diff(heads) > 0)
    probe = Probe(rclpy_context)
    bodies = probe.collect(BodyPose, "/body/pose")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start(graph, body_model)
        replay(probe, inputs, bodies, max(inputs.windows) + 1, node.log)
        assert node.popen.poll() is None
    stamps = [stamp_ns(b.header.stamp) for b in bodies]
    assert stamps == heads[: max(inputs.windows) + 1]
    joints = np.array([[pose_to_numpy(p)[0] for p in b.poses] for b in bodies])
    assert np.isfinite(joints).all()
    # bodies between model frames move with the head: no frozen copies of the frame before
    assert np.all(np.abs(np.diff(joints[:, skeleton.HEAD], axis=0)).max(axis=1) > 0)


def test_a_burst_of_live_windows_with_a_queue_of_one(tmp_path, rclpy_context, body_model) -> None:
    """The body generator as config/live.yaml sets it (window_queue_depth 1, windows afresh,
    coupled sampling, smoothing): windows that arrive while one is generated give way to the
    newest, counted on /diagnostics; live windows overlap, so from the first window the node
    takes (the burst's first may itself give way) to the newest, every head pose gets its body."""
    live = yaml.safe_load(find_resource("config/live.yaml").read_text())
    live = live["body_generator"]["ros__parameters"]
    assert live["window_queue_depth"] == 1
    inputs = body_inputs(find_resource("bags/bandai_test_walk"), frames=90, stride=1)
    burst = [inputs.windows[i] for i in range(60, 90)]  # 30 windows, each 40 frames long
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    windows = probe.publisher(ImputedHandTrajectory, "/hands/imputed")
    bodies = probe.collect(BodyPose, "/body/pose")
    diags = probe.collect(DiagnosticArray, "/diagnostics", wait=False)
    last = stamp_ns(burst[-1].stamps[-1])
    with ProcessGraph(tmp_path / "logs") as graph:
        # 32 samples (~5x the generation time): afresh windows at live.yaml's 4 samples can be
        # generated as fast as the burst arrives (CI once superseded none), so nothing gave way
        # and a deep head reader: the test's head poses all come first, faster than real time
        # (live.yaml's 30 would lose some on a busy machine; that queue is not under test here)
        node = start(graph, body_model, **{**live, "num_samples": 32, "head_queue_depth": 1000})
        assert probe.wait_for_subscribers(), node.log()
        for head in inputs.heads:
            heads.publish(head)
            probe.spin_for(0.002)
        probe.spin_for(0.5)  # every head pose is in before the burst
        # the first alone, so that the rest come while it is generated: sent all at once, the
        # newest may replace the others before any is taken, which leaves nothing to count
        windows.publish(burst[0])
        probe.spin_for(0.01)
        for window in burst[1:]:
            windows.publish(window)
        assert probe.spin_until(
            lambda: any(stamp_ns(b.header.stamp) == last for b in bodies), 30
        ), (len(bodies), node.log())
        assert probe.spin_until(
            lambda: any("dropped: superseded by a newer window" in values(s)
                        for s in diagnostics_of(diags, NODE)), 5,
        ), node.log()  # fmt: skip
        probe.spin_for(1.2)  # the last /diagnostics
        assert node.popen.poll() is None
        assert "ignored" not in node.log() or "regression" in node.log(), node.log()
    got = [stamp_ns(b.header.stamp) for b in bodies]
    stamps = [stamp_ns(h.header.stamp) for h in inputs.heads]
    firsts = [stamp_ns(w.stamps[0]) for w in burst]
    assert got[0] in firsts and got[-1] == last
    assert got == stamps[stamps.index(got[0]) : stamps.index(last) + 1]  # none missing, in order
    shown = [values(s) for s in diagnostics_of(diags, NODE)]
    superseded = max(int(v.get("dropped: superseded by a newer window", 0)) for v in shown)
    generated = max(int(v.get("windows generated", 0)) for v in shown)
    # Windows replaced before the first one taken leave no gap to count: counted from there on.
    taken_from = firsts.index(got[0])
    assert superseded > 0 and superseded + generated == len(burst) - taken_from, (
        superseded, generated, taken_from)  # fmt: skip


def test_missing_model_reports_and_keeps_serving(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start(graph, tmp_path / "no_model_here")
        assert probe.spin_until(
            lambda: any(level(s) == 2 for s in diagnostics_of(diags, NODE)), 20
        ), node.log()
        probe.spin_for(1.2)  # it retries and stays up
        assert node.popen.poll() is None
    errors = [s for s in diagnostics_of(diags, NODE) if level(s) == 2]
    assert "no_model_here" in errors[-1].message
    assert values(errors[-1])["state"] == "unconfigured"
    assert "Traceback" not in node.log()
    assert node.log().count("cannot load the body generator model") >= 2


def test_an_execution_provider_this_machine_lacks_falls_back_to_the_cpu(
    tmp_path, rclpy_context
) -> None:
    probe = Probe(rclpy_context)
    diags = probe.collect(DiagnosticArray, "/diagnostics")

    def note() -> str:
        found = [values(s).get("execution provider", "") for s in diagnostics_of(diags, NODE)]
        return next((v for v in reversed(found) if v), "")

    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("body_generator", {"execution_provider": "cuda"})
        assert probe.spin_until(lambda: bool(note()), 20), node.log()
        assert node.popen.poll() is None
    assert "'cuda'" in note() and "using the CPU" in note()
    assert "active" in node.log() and "Traceback" not in node.log()
