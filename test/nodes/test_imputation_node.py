"""The imputation node across processes: layout, streaming, bad input, missing model."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from dsposer_msgs.msg import HandObservations, ImputedHandTrajectory
from geometry_msgs.msg import PoseStamped
from helpers.imputation_inputs import BASE_NS, PERIOD_NS, hands_msg, head_msg
from helpers.ros_probe import Probe, diagnostics_of, level, values

from dsposer_ros.launching import ProcessGraph, wait_until
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import imputed_trajectory_to_numpy


@pytest.fixture(scope="module")
def model_dir() -> Path:
    """The bundled model, or another one named by DSPOSER_IMPUTER_MODEL."""
    return Path(os.environ.get("DSPOSER_IMPUTER_MODEL") or find_resource("models/hand_imputer"))


def start_imputation(graph: ProcessGraph, model: Path) -> object:
    return graph.start("imputation", {"model_dir": str(model), "retry_configure_s": 0.5})


def test_publishes_decodable_windows_every_stride(tmp_path, rclpy_context, model_dir) -> None:
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    hands = probe.publisher(HandObservations, "/hands/observations")
    out = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start_imputation(graph, model_dir)
        assert probe.wait_for_subscribers(), node.log()
        visible = [(i % 10 < 3, i % 7 == 0) for i in range(70)]
        for i in range(70):
            heads.publish(head_msg(i))
            hands.publish(hands_msg(i, visible[i]))
            probe.spin_for(0.005)
        assert probe.spin_until(lambda: len(out) >= 3, 20), node.log()
        assert node.popen.poll() is None
    first, last = out[0], out[-1]
    assert len(first.stamps) == 20 and len(last.stamps) == 40  # partial window, then full
    assert first.hand_dimensions == len(first.dimension_names) and first.ensemble_size >= 2
    assert first.header.frame_id == "world"
    arrays = imputed_trajectory_to_numpy(last)
    assert arrays["mean"].shape == (40, 2, first.hand_dimensions)
    assert (arrays["aleatoric"] > 0).all() and (arrays["epistemic"] >= 0).all()
    frames = (arrays["stamps_ns"] - BASE_NS) // PERIOD_NS
    assert np.array_equal(frames, np.arange(20, 60))
    assert np.array_equal(arrays["observed"], np.array(visible)[20:60])


def test_bad_input_is_dropped_reported_and_survived(tmp_path, rclpy_context, model_dir) -> None:
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    hands = probe.publisher(HandObservations, "/hands/observations")
    out = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start_imputation(graph, model_dir)
        assert probe.wait_for_subscribers(), node.log()
        for i in range(25):
            heads.publish(head_msg(i))
            if i == 5:
                bad = head_msg(i)
                bad.pose.position.x = float("nan")
                heads.publish(bad)
                heads.publish(head_msg(i))  # duplicate stamp
                wrong = head_msg(i)
                wrong.header.frame_id = "map"
                heads.publish(wrong)
                for quat in ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 1.0), (1e300, 0.0, 0.0, 1.0)):
                    not_a_rotation = head_msg(i + 1)
                    o = not_a_rotation.pose.orientation
                    o.x, o.y, o.z, o.w = quat
                    heads.publish(not_a_rotation)
                huge = head_msg(i + 1)
                huge.pose.position.z = 1e300
                heads.publish(huge)
            nan_hands = hands_msg(i, (True, True))
            if i == 7:
                nan_hands.left.wrist_pose.position.y = float("inf")
                nan_hands.right.wrist_pose.orientation.w = 0.0  # a zero quaternion
            hands.publish(nan_hands)
            probe.spin_for(0.005)
        # A bag loop: time jumps back; the node resets and keeps publishing.
        for i in range(25):
            heads.publish(head_msg(i, t0=BASE_NS - 10**9))
            hands.publish(hands_msg(i, (False, True), t0=BASE_NS - 10**9))
            probe.spin_for(0.005)
        assert probe.spin_until(lambda: len(out) >= 2, 20), node.log()
        probe.spin_until(
            lambda: any("resets" in values(s) for s in diagnostics_of(diags, "/imputation")), 5
        )
        assert node.popen.poll() is None, node.log()
    statuses = diagnostics_of(diags, "/imputation")
    last = values(statuses[-1])
    assert last["resets"] == "1"
    reported = {k for s in statuses for k in values(s) if k.startswith("dropped")}
    assert {"dropped: head pose position not finite", "dropped: wrong frame_id",
            "dropped: head pose out of order or duplicate", "dropped: head pose zero quaternion",
            "dropped: head pose quaternion not unit", "dropped: head pose position beyond 100 km",
            "dropped: visible hand position not finite",
            "dropped: visible hand zero quaternion"} <= reported  # fmt: skip
    assert values(statuses[-1])["dropped: head pose quaternion not unit"] == "2"
    assert any(level(s) == 1 for s in statuses)
    assert "Traceback" not in node.log()
    assert "RuntimeWarning" not in node.log()
    after_reset = imputed_trajectory_to_numpy(out[-1])
    assert after_reset["stamps_ns"][-1] < BASE_NS


def test_missing_model_reports_and_keeps_serving(tmp_path, rclpy_context) -> None:
    probe = Probe(rclpy_context)
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    with ProcessGraph(tmp_path / "logs") as graph:
        node = start_imputation(graph, tmp_path / "no_model_here")
        assert probe.spin_until(
            lambda: any(level(s) == 2 for s in diagnostics_of(diags, "/imputation")), 20
        ), node.log()
        probe.spin_for(1.5)  # it retries and stays up
        assert node.popen.poll() is None
    errors = [s for s in diagnostics_of(diags, "/imputation") if level(s) == 2]
    assert "no_model_here" in errors[-1].message and "missing" in errors[-1].message
    assert "Traceback" not in node.log()
    assert node.log().count("cannot load the imputation model") >= 2


def test_an_execution_provider_this_machine_lacks_falls_back_to_the_cpu(
    tmp_path, rclpy_context, model_dir
) -> None:
    probe = Probe(rclpy_context)
    diags = probe.collect(DiagnosticArray, "/diagnostics")

    def note() -> str:
        found = [
            values(s).get("execution provider", "") for s in diagnostics_of(diags, "/imputation")
        ]
        return next((v for v in reversed(found) if v), "")

    with ProcessGraph(tmp_path / "logs") as graph:
        params = {"model_dir": str(model_dir), "execution_provider": "tensorrt"}
        node = graph.start("imputation", params)
        assert probe.spin_until(lambda: bool(note()), 20), node.log()
        assert node.popen.poll() is None
    assert "tensorrt" in note() and "using the CPU" in note()
    assert "using the CPU" in node.log() and "active" in node.log()


def test_the_interpolation_blend_and_its_check_are_parameters(tmp_path, rclpy_context,
                                                              model_dir) -> None:
    """The same inputs with the blend on (with and without its observation check) and off: the
    same observations, variances and stamps, different means between observations (the bundled
    model has a fitted blend with a check; the left hand is seen in three runs), and the log
    names the setting."""
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    hands = probe.publisher(HandObservations, "/hands/observations")
    out = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    visible = [(i % 10 < 3, i % 7 == 0) for i in range(30)]
    first: dict[tuple[bool, bool], dict] = {}
    for blend, check in ((True, True), (True, False), (False, True)):
        out.clear()
        with ProcessGraph(tmp_path / f"logs_{blend}_{check}") as graph:
            node = graph.start("imputation", {"model_dir": str(model_dir),
                                              "interpolation_blend": blend,
                                              "observation_check": check})
            assert probe.wait_for_subscribers(), node.log()
            for i in range(30):
                heads.publish(head_msg(i))
                hands.publish(hands_msg(i, visible[i]))
                probe.spin_for(0.005)
            assert probe.spin_until(lambda: len(out) >= 1, 20), node.log()
        assert f"interpolation blend {'on' if blend else 'off'}" in node.log()
        assert ("observation check" in node.log()) == (blend and check)
        first[blend, check] = imputed_trajectory_to_numpy(out[0])
    on, unchecked, off = first[True, True], first[True, False], first[False, True]
    assert np.array_equal(on["stamps_ns"], off["stamps_ns"])
    assert np.array_equal(on["observed"], off["observed"])
    # the check's row rides in the same ONNX batch: float32 rounding may differ a little
    np.testing.assert_allclose(on["aleatoric"], off["aleatoric"], rtol=1e-5)
    np.testing.assert_allclose(on["aleatoric"], unchecked["aleatoric"], rtol=1e-5)
    obs = on["observed"]
    np.testing.assert_allclose(on["mean"][obs], off["mean"][obs], atol=1e-6)
    assert np.abs(on["mean"][~obs] - off["mean"][~obs]).max() > 1e-3
    assert np.abs(on["mean"][~obs] - unchecked["mean"][~obs]).max() > 1e-4


def test_the_head_regressor_blend_is_opt_in(tmp_path, rclpy_context, model_dir) -> None:
    """Off by default; on, only the hand never seen in the window moves, and the log says so."""
    if not (model_dir / "hand_imputer.json").read_text().count('"head_regressor_blend": {'):
        pytest.skip(f"{model_dir} has no head-regressor blend")
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    hands = probe.publisher(HandObservations, "/hands/observations")
    out = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    first: dict[bool, dict] = {}
    for on in (False, True):
        out.clear()
        params = {"model_dir": str(model_dir)} | ({"head_regressor_blend": True} if on else {})
        with ProcessGraph(tmp_path / f"logs_{on}") as graph:
            node = graph.start("imputation", params)
            assert probe.wait_for_subscribers(), node.log()
            for i in range(30):
                heads.publish(head_msg(i))
                hands.publish(hands_msg(i, (i % 10 < 3, False)))  # the right hand never seen
                probe.spin_for(0.005)
            assert probe.spin_until(lambda: len(out) >= 1, 20), node.log()
        assert f"head-regressor blend {'on' if on else 'off'}" in node.log()
        first[on] = imputed_trajectory_to_numpy(out[0])
    off, on_ = first[False], first[True]
    np.testing.assert_allclose(on_["mean"][:, 0], off["mean"][:, 0], atol=1e-6)  # left: seen
    assert np.abs(on_["mean"][:, 1, :3] - off["mean"][:, 1, :3]).max() > 1e-3


def test_live_windows_superseded_in_a_burst_are_left_out(tmp_path, rclpy_context, model_dir):
    """Live settings (a window per frame, config/live.yaml's catch-up): held-back input sent at
    once is worked through without a window for every frame of it, counted as skips (left out
    while catching up, or superseded by frames that were waiting in the readers); the frames
    before it (all but a machine hiccup's few) and those after it (once caught up) each get
    their window, and never more than half a window (20 frames) lies between two windows'
    newest frames, so every frame is in one."""
    probe = Probe(rclpy_context)
    heads = probe.publisher(PoseStamped, "/hmd/pose")
    hands = probe.publisher(HandObservations, "/hands/observations")
    out = probe.collect(ImputedHandTrajectory, "/hands/imputed")
    diags = probe.collect(DiagnosticArray, "/diagnostics")

    def send(i: int) -> None:
        heads.publish(head_msg(i))
        hands.publish(hands_msg(i, (i % 10 < 3, i % 7 == 0)))

    def ends() -> set[int]:
        return {(int(m.stamps[-1].sec) * 10**9 + m.stamps[-1].nanosec - BASE_NS) // PERIOD_NS
                for m in out}  # fmt: skip

    params = {"model_dir": str(model_dir), "stride": 1, "min_frames": 1, "catch_up_lag_s": 0.25}
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("imputation", params)
        assert probe.wait_for_subscribers(), node.log()
        for i in range(45):  # live, 30 Hz
            send(i)
            probe.spin_for(PERIOD_NS / 1e9)
        assert probe.spin_until(lambda: 44 in ends(), 10), node.log()
        probe.spin_for(1.5)  # held back ...
        for i in range(45, 90):  # ... then all at once
            send(i)
        for i in range(90, 120):
            send(i)
            probe.spin_for(PERIOD_NS / 1e9)
        assert probe.spin_until(lambda: 119 in ends(), 10), node.log()
        probe.spin_for(1.2)  # the next /diagnostics
        assert node.popen.poll() is None, node.log()
    status = values(diagnostics_of(diags, "/imputation")[-1])
    skipped = sum(int(status.get(f"skipped: window superseded {why}", "0"))
                  for why in ("while catching up", "by frames that were waiting"))  # fmt: skip
    published = ends()
    # live: a window for every frame while the node keeps up; a hiccup of the loaded machine
    # over catch_up_lag_s is a backlog too (frames 8-11 once left out so in CI), so a few may go
    missed_live = set(range(45)) - published
    assert len(missed_live) <= 5, sorted(missed_live)
    assert set(range(105, 120)) <= published  # caught up
    in_order = sorted(published)
    assert max(b - a for a, b in itertools.pairwise(in_order)) <= 21  # half a window
    # most of the burst is left out (every window: all 45); how many get a window depends on
    # how fast the node drains it (10-15 of 45 seen on a loaded 2-core machine)
    assert skipped >= 30 and len(published & set(range(45, 90))) <= 22
    assert "Traceback" not in node.log()


def test_catch_up_is_off_at_a_stride_above_one(tmp_path, rclpy_context, model_dir) -> None:
    """A window left out at T_s = 20 would be answered only 20 frames later: the node says so
    and computes every due window."""
    with ProcessGraph(tmp_path / "logs") as graph:
        node = graph.start("imputation", {"model_dir": str(model_dir), "catch_up_lag_s": 0.25})
        assert wait_until(lambda: "active" in node.log(), 20), node.log()
    assert "catch_up_lag_s is for stride 1; off at 20" in node.log()
