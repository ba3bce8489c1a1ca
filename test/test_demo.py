"""`dsposer demo` on a bundled test bag: the whole chain across processes, results on disk."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.bags.io import BagReader, BagWriter
from dsposer_ros.demo import run_demo
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import stamp_ns


def test_demo_replays_a_bundled_bag_through_the_graph(tmp_path: Path) -> None:
    bag = find_resource("bags/bandai_test_wave")
    summary = run_demo(bag=bag, out_dir=tmp_path, rate=1.0)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert (tmp_path / "hands.png").stat().st_size > 10_000
    assert "imputed error" in summary and (tmp_path / "summary.md").exists()
    # 198 frames at stride 20: every frame after the first partial window has an imputation.
    assert metrics["frames"] == 198
    assert metrics["windows_published"] >= 9
    assert metrics["frames_with_imputation"] >= 180
    for hand in ("left", "right"):
        entry = metrics[hand]
        assert entry["invisible_frames_scored"] > 50
        # Real motion, real model: far better than nothing, not a number tuned to this bag.
        assert 0 < entry["imputed_error_cm"] < 40
        assert 0.5 < entry["coverage_2sigma"] <= 1.0
    levels = {name: d["level"] for name, d in metrics["diagnostics"].items()}
    assert set(levels) >= {"/bag_player", "/hand_detection", "/imputation", "/bag_recorder"}
    assert all(level == 0 for level in levels.values()), metrics["diagnostics"]
    assert (tmp_path / "recorded" / "metadata.yaml").exists()


def test_demo_in_video_mode_on_the_egocentric_bag(tmp_path: Path) -> None:
    bag = find_resource("bags/bandai_test_egocentric")
    run_demo(bag=bag, out_dir=tmp_path, rate=0.5, mode="video")
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["frames"] == 221 and metrics["windows_published"] >= 10
    # Hands found in the composited pixels drive the imputation (see the end-to-end video test
    # for detection accuracy; here the chain only has to carry them through).
    assert 0.3 < metrics["left"]["visible_share"] < 0.9
    assert 0.3 < metrics["right"]["visible_share"] < 0.95
    levels = [d["level"] for d in metrics["diagnostics"].values()]
    assert levels and all(level == 0 for level in levels), metrics["diagnostics"]


def take_boundary_bag(out: Path, seconds_each_side: float = 1.5) -> Path:
    """A few seconds of the bundled demo bag around its first gap between takes (the window
    resets there), so both the stride and the reset are exercised."""
    source = find_resource("bags/bandai_demo_hands")
    with BagReader(source) as reader:
        heads = [m.log_time_ns for m in reader.messages(["/hmd/pose"])]
        gap = next(i for i in range(1, len(heads)) if heads[i] - heads[i - 1] > 500_000_000)
        begin = heads[gap - 1] - int(seconds_each_side * 1e9)
        end = heads[gap] + int(seconds_each_side * 1e9)
        with BagWriter(out) as writer:
            for info in reader.topics().values():
                writer.add_topic(info.topic, info.msgtype)
            for m in reader.messages():
                if begin <= m.log_time_ns <= end:
                    writer.write_raw(m.topic, m.data, m.log_time_ns)
    return out


def replay_outputs(recorded: Path) -> tuple[list[tuple], list[tuple]]:
    """(observations as tuples, imputed windows as (stamp, frame stamps, arrays, observed))."""
    observations, windows = [], []
    with BagReader(recorded) as bag:
        for m, msg in bag.decoded(["/hands/observations", "/hands/imputed"]):
            stamp = stamp_ns(msg.header.stamp)
            if m.topic == "/hands/observations":
                hands = (msg.left, msg.right)
                observations.append(
                    (stamp, *(h.visible for h in hands), *(h.wrist_pose.position.x for h in hands))
                )
            else:
                arrays = [np.asarray(a, float) for a in
                          (msg.mean, msg.aleatoric_variance, msg.epistemic_variance)]  # fmt: skip
                frames = [stamp_ns(s) for s in msg.stamps]
                windows.append((stamp, frames, arrays, list(msg.observed)))
    return observations, windows


def test_replay_as_fast_as_possible_gives_the_1x_result(tmp_path: Path) -> None:
    bag = take_boundary_bag(tmp_path / "boundary")
    results = {}
    for rate in (1.0, 0.0):
        out = tmp_path / f"rate{rate:g}"
        run_demo(bag=bag, out_dir=out, rate=rate)
        metrics = json.loads((out / "metrics.json").read_text())
        # The window reset at the gap is a warning that is still showing when the bag ends.
        diagnostics = metrics.pop("diagnostics").items()
        status = {name: (d["level"], d["message"]) for name, d in diagnostics}
        assert all(level < 2 for level, _ in status.values()), (rate, status)
        results[rate] = (metrics, status, *replay_outputs(out / "recorded"))
    (metrics1, status1, obs1, win1), (metrics0, status0, obs0, win0) = results[1.0], results[0.0]
    # A window reset stays on /diagnostics for 5 s of wall time: whether the last status still
    # shows it depends on how long the run took to stop, not on what it computed.
    def settled(status: dict) -> dict:
        return {n: (0, "ok") if m.startswith("window reset") else (lv, m)
                for n, (lv, m) in status.items()}  # fmt: skip

    assert settled(status0) == settled(status1)
    frames = sum(1 for _ in BagReader(bag).messages(["/ground_truth/hands"]))
    assert len(obs1) == frames == 92 and obs0 == obs1  # every frame answered, identically
    # 46 frames each side of the gap: windows at frames 20 and 40 of each take.
    assert len(win1) == len(win0) == 4
    for w1, w0 in zip(win1, win0, strict=True):
        assert w0[0] == w1[0] and w0[1] == w1[1] and w0[3] == w1[3]
        for a1, a0 in zip(w1[2], w0[2], strict=True):
            np.testing.assert_allclose(a0, a1, rtol=1e-5, atol=1e-7)
    for hand in ("left", "right"):
        assert metrics0.pop(hand) == pytest.approx(metrics1.pop(hand), rel=1e-6)
    body0, body1 = metrics0.pop("body"), metrics1.pop("body")
    for body in (body0, body1):  # wall-clock figures, not results
        assert body.pop("latency_ms_p50_p95_max").startswith("p50")
    assert body0 == pytest.approx(body1, rel=1e-6) and body0["frames_scored"] > 40
    assert metrics0 == metrics1
