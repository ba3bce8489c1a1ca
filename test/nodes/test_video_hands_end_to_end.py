"""Egocentric bag with real hand pixels -> bag_player -> hand_detection (video) -> ground truth.

bags/bandai_test_egocentric (dsposer_ros/bags/converters/egocentric.py): a real open-palm photo
composited at the projected ground-truth wrists of a held-out Bandai take, seen by a virtual
headset camera. Played on the real middleware at half speed; the test waits for the node's
answers (one HandObservations per image) instead of sleeping.

Thresholds, from what was measured on this bag (offline: `python -m
dsposer_ros.bags.converters.egocentric --evaluate bags/bandai_test_egocentric`; this test gives
the same figures through the middleware, `pytest -s` prints them): recall on frames with the hand
fully in view 1.00 (left, 96 frames) and 0.87 (right, 152 frames: 20 consecutive frames are
missed where the two composited hands overlap); no hand on any frame where that hand was not
composited; 3D wrist error median 1.6 / 2.2 cm, 90th percentile 4.2 / 6.0 cm; lifted depth 0.96 x
the true depth (the model's hand is 0.173 m long, the composited one 0.18 m); the lifted wrist
reprojects 6-7 px (median) from the projected GT wrist. The asserted bounds (recall >= 0.8,
median < 4 cm, p90 < 8 cm, depth ratio 0.96 +- 0.03, < 12 px) leave margin for frames the node
may lose or track differently under CPU load.

A second node runs guided (video.guided, with search regions) on a stand-in for the imputer (no
trained imputer is bundled yet): the GT wrists + 5 cm noise, variance (5 cm)^2. It must find at
least as well and skip the palm detector on some of the 13 hand-free frames.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from dsposer_msgs.msg import HandObservation, HandObservations, ImputedHandTrajectory
from helpers.ros_probe import Probe, diagnostics_of, values
from rclpy.duration import Duration

from dsposer_ros.bags.converters.egocentric import read_hands_in_image
from dsposer_ros.bags.converters.egocentric_render import (
    PHOTO_MODEL_HAND_LENGTH_M,
    EgocentricCamera,
)
from dsposer_ros.bags.io import BagReader
from dsposer_ros.detection.lift import project
from dsposer_ros.detection.model_files import LANDMARK_ONNX, PALM_ONNX, default_model_dir
from dsposer_ros.launching import ProcessGraph
from dsposer_ros.ros.conversions import pose_to_numpy, stamp_ns

BAG = Path(__file__).resolve().parents[2] / "bags" / "bandai_test_egocentric"
HAND_LENGTH_M = 0.18  # what the bag was made with (converter default)
RATE = 0.4
PLAYED = ["/hmd/pose", "/camera/camera_info", "/camera/image_raw/compressed"]


@pytest.fixture(scope="module")
def model_installed() -> None:
    d = default_model_dir()
    if not ((d / PALM_ONNX).is_file() and (d / LANDMARK_ONNX).is_file()):
        msg = f"hand model not installed in {d}; run scripts/fetch_hand_model.py"
        if os.environ.get("DSPOSER_REQUIRE_HAND_MODEL", "") == "1":
            pytest.fail(msg)
        pytest.skip(msg)


def head_poses(bag: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    with BagReader(bag) as r:
        return {stamp_ns(msg.header.stamp): (
            np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z]),
            np.array([msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
                      msg.pose.orientation.w]),
        ) for _, msg in r.decoded(["/hmd/pose"])}  # fmt: skip


def imputed_stand_in(stamps: np.ndarray, truth: np.ndarray, sigma: float = 0.05):
    """A stand-in for the imputer (no trained model is bundled yet): the whole take's GT wrists
    plus N(0, sigma^2) noise, variance sigma^2, as one ImputedHandTrajectory."""
    from dsposer_ros.ros.conversions import imputed_trajectory_msg

    rng = np.random.default_rng(0)
    mean = truth + rng.normal(0.0, sigma, truth.shape)
    var = np.full(truth.shape, sigma**2)
    return imputed_trajectory_msg(
        stamps, mean, var, np.zeros_like(var), np.zeros(truth.shape[:2], bool),
        frame_id="world", representation="position", dimension_names=["x", "y", "z"],
        ensemble_size=1,
    )  # fmt: skip


def run_graph(
    tmp_path: Path, stamps: np.ndarray, truth: np.ndarray
) -> tuple[list[HandObservations], list[HandObservations], list[DiagnosticArray]]:
    """Replay the bag through two video nodes: plain, and guided by a stand-in imputer."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    probe = Probe(context)
    plain = probe.collect(HandObservations, "/hands/observations")
    guided = probe.collect(HandObservations, "/hands/observations_guided")
    diags = probe.collect(DiagnosticArray, "/diagnostics")
    imputed = probe.publisher(ImputedHandTrajectory, "/test/imputed")
    camera = EgocentricCamera()
    # Readers deep enough for the whole bag: this test scores detection through the middleware,
    # not whether the detector keeps up (125 ms a frame on 2 loaded cores, against 12 images a
    # second: a 30-deep reader overflowed and lost a third of them; bench-graph --mode video
    # measures keeping up).
    video = {"mode": "video", "video.compressed": True, "video.queue_depth": 256,
             "video.camera_in_head": camera.camera_in_head.tolist()}  # fmt: skip
    frames = len(stamps)
    try:
        with ProcessGraph(tmp_path / "logs") as graph:
            node = graph.start("hand_detection", video)
            guided_node = graph.start("hand_detection", {
                **video, "output_topic": "/hands/observations_guided", "video.guided": True,
                "video.guided_topic": "/test/imputed", "video.guided_search_regions": True,
            }, name="hand_detection_guided", remap={"__node": "hand_detection_guided"})  # fmt: skip
            assert probe.wait_for_subscribers(), guided_node.log()
            stand_in = imputed_stand_in(stamps, truth)
            imputed.publish(stand_in)
            # under load a reader counted by the writer may not have matched it back yet
            assert imputed.wait_for_all_acked(Duration(seconds=15)), guided_node.log()
            # The nodes subscribe to the images only once their model is loaded, one after the
            # other; the player waits for one subscriber per topic, so without this the guided
            # node, loading second on a loaded machine, lost the bag's first (hand-free) frames.
            image_topic = "/camera/image_raw/compressed"
            assert probe.spin_until(lambda: probe.node.count_subscribers(image_topic) >= 2, 60), \
                guided_node.log()
            player = graph.start("bag_player", {
                "bag": str(BAG), "rate": RATE, "topics": PLAYED, "wait_for_subscribers_s": 30.0,
                "wait_settle_s": 1.0, "wait_min_subscribers": 2,
            })  # fmt: skip
            # sent again while the bag plays, as an imputer publishes on: a guided node that had
            # not taken in the first one (a loaded machine) gets it before the hand-free frames
            deadline = time.monotonic() + 50
            while player.popen.poll() is None and time.monotonic() < deadline:
                imputed.publish(stand_in)
                probe.spin_for(0.5)
            done = player.popen.poll() is not None
            assert done, player.log()
            assert "starting with" not in player.log(), node.log()
            # then wait for the nodes to answer what is still queued (no answer for 3 s: done)
            last = -1
            while last < len(plain) + len(guided) < 2 * frames:
                last = len(plain) + len(guided)
                probe.spin_for(3.0)
            probe.spin_for(2.5)  # more /diagnostics with every count (1 s period, or late)
            for n in (node, guided_node):
                assert n.popen.poll() is None, n.log()
                assert "Traceback" not in n.log(), n.log()
    finally:
        probe.close()
        rclpy.try_shutdown(context=context)
    return list(plain), list(guided), list(diags)


def score(out: list[HandObservations], stamps: np.ndarray, share: np.ndarray, truth: np.ndarray,
          heads: dict, label: str, counts: dict | None = None) -> None:
    """Check one node's answers against the composited ground truth (`counts`: the node's last
    /diagnostics values, shown when too few frames were answered)."""
    index = {int(s): i for i, s in enumerate(stamps)}
    answered = [m for m in out if stamp_ns(m.header.stamp) in index]
    # Images are best effort: under load one may still be lost on the way (not in the reader,
    # deep enough for the bag); the scores below are over the frames answered.
    assert len(answered) >= 0.9 * len(stamps), \
        f"{label}: {len(answered)} of {len(stamps)}; its /diagnostics: {counts}"
    camera = EgocentricCamera()
    found = np.zeros((len(stamps), 2), bool)
    asked = np.zeros(len(stamps), bool)
    err = np.full((len(stamps), 2), np.nan)
    depth_ratio = np.full((len(stamps), 2), np.nan)
    pixel = np.full((len(stamps), 2), np.nan)
    for msg in answered:
        i = index[stamp_ns(msg.header.stamp)]
        asked[i] = True
        t = camera.t_world_optical(*heads[int(stamps[i])])
        for side, hand in enumerate((msg.left, msg.right)):
            if not hand.visible:
                continue
            assert hand.source == HandObservation.SOURCE_EGOCENTRIC_VIDEO
            assert 0.5 <= hand.confidence <= 1.0
            found[i, side] = True
            wrist = pose_to_numpy(hand.wrist_pose)[0]
            err[i, side] = np.linalg.norm(wrist - truth[i, side])
            p_true = t[:3, :3].T @ (truth[i, side] - t[:3, 3])
            p_lift = t[:3, :3].T @ (wrist - t[:3, 3])
            depth_ratio[i, side] = p_lift[2] / p_true[2]
            pixel[i, side] = np.linalg.norm(
                project(p_lift[None], camera.k)[0] - project(p_true[None], camera.k)[0]
            )
    full = (share >= 0.999) & asked[:, None]
    absent = (share == 0) & asked[:, None]
    for side in (0, 1):  # the figures, for `pytest -s`
        ok = full[:, side] & found[:, side]
        print(f"{label} side {side}: answered {asked.sum()}/{len(stamps)}, recall "
              f"{found[full[:, side], side].mean():.3f} of {full[:, side].sum()}, invented "
              f"{found[absent[:, side], side].sum()} of {absent[:, side].sum()}, 3D error median "
              f"{100 * np.median(err[ok, side]):.1f} cm p90 "
              f"{100 * np.percentile(err[ok, side], 90):.1f} cm max {100 * err[ok, side].max():.1f}"
              f" cm, depth ratio {np.median(depth_ratio[ok, side]):.3f}, wrist reprojection "
              f"{np.median(pixel[ok, side]):.1f} px")
    for side in (0, 1):
        # enough fully visible frames to score (the bag has 96 / 152; up to a quarter of the
        # frames may go unanswered above, which left 77 of the 96 once on a slow machine)
        assert full[:, side].sum() >= 60, f"{label} side {side}: {full[:, side].sum()} frames"
        recall = found[full[:, side], side].mean()
        assert recall >= 0.8, f"{label} side {side}: recall {recall:.2f}"
        # nothing on a side that is not in the image: no invented hand, no left/right swap
        assert found[absent[:, side], side].sum() == 0, f"{label} side {side}"
        ok = full[:, side] & found[:, side]
        assert np.median(err[ok, side]) < 0.04, f"{label} side {side}"
        assert np.percentile(err[ok, side], 90) < 0.08, f"{label} side {side}"
        # the lifted depth is scaled by the model's hand size over the composited one
        expected = PHOTO_MODEL_HAND_LENGTH_M / HAND_LENGTH_M
        assert abs(np.median(depth_ratio[ok, side]) - expected) < 0.03
        assert np.median(pixel[ok, side]) < 12.0
    assert not found[absent.all(axis=1)].any()  # frames without any hand: none invented


def test_video_mode_finds_the_composited_hands(tmp_path: Path, model_installed: None) -> None:
    stamps, share, truth = read_hands_in_image(BAG)
    heads = head_poses(BAG)
    plain, guided, diags = run_graph(tmp_path, stamps, truth)
    last = {name: values(diagnostics_of(diags, name)[-1])
            for name in ("/hand_detection", "/hand_detection_guided")}
    score(plain, stamps, share, truth, heads, "full-frame", last["/hand_detection"])
    score(guided, stamps, share, truth, heads, "guided", last["/hand_detection_guided"])
    for name, v in last.items():
        print(f"{name}: {v.get('detection ms per frame')} ms per frame, "
              f"{v.get('guided: palm search skipped', 0)} frames skipped")
    assert "guided: palm search skipped" not in last["/hand_detection"]
    # guidance loses no hand the full-frame search finds, on the frames both answered (images are
    # best effort: under load one node may lose frames the other gets; CI once saw 128 vs 149
    # counted over all frames)
    both = {stamp_ns(m.header.stamp) for m in guided} & {stamp_ns(m.header.stamp) for m in plain}
    seen = {label: sum(m.right.visible for m in out if stamp_ns(m.header.stamp) in both)
            for label, out in (("guided", guided), ("plain", plain))}  # fmt: skip
    assert len(both) >= 0.9 * len(stamps), len(both)
    assert seen["guided"] >= seen["plain"] - 3, seen
    # The stand-in puts both hands outside the image on most of the 13 hand-free frames, the
    # bag's first: those a loaded machine lost (best-effort images and head poses, first
    # messages) the node never saw, so the bound is on the hand-free frames it answered. The
    # count is cumulative: the largest reported (a last status may predate the last frames).
    free = {int(s) for s in stamps[(share == 0).all(axis=1)]}
    answered_free = len({stamp_ns(m.header.stamp) for m in guided} & free)
    skipped = [int(values(s).get("guided: palm search skipped", 0))
               for s in diagnostics_of(diags, "/hand_detection_guided")]  # fmt: skip
    print(f"guided: {answered_free} of {len(free)} hand-free frames answered, "
          f"{max(skipped)} skipped the palm search")
    assert answered_free >= 5, f"only {answered_free} of {len(free)} hand-free frames answered"
    assert max(skipped) >= min(5, answered_free - 4)
