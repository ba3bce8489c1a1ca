"""Headset conventions, floor calibration and the input check, on streams made from our bags."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.resources import find_resource
from dsposer_ros.signals.conventions import CONVENTIONS, ConventionError, from_rep103, to_rep103
from dsposer_ros.signals.headset_calibration import calibrate
from dsposer_ros.signals.input_check import StreamSamples, check, samples_from_bag

BAGS = ("bandai_test_walk", "bandai_demo_hands", "bandai_test_wave", "bandai_test_egocentric")


def _in_convention(s: StreamSamples, convention: str) -> StreamSamples:
    pos, quat = from_rep103(s.positions, s.quats_xyzw, convention)
    hands, _ = from_rep103(s.hand_positions, None, convention)
    return StreamSamples(s.stamps_s, pos, quat, s.hand_stamps_s, hands, s.hand_visible)


@pytest.fixture(scope="module")
def streams() -> dict[str, StreamSamples]:
    return {b: samples_from_bag(str(find_resource(f"bags/{b}")), max_seconds=10) for b in BAGS}


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_round_trip_and_proper_rotations(convention: str) -> None:
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(50, 3))
    quat = rng.normal(size=(50, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    p2, q2 = to_rep103(*from_rep103(pos, quat, convention), convention)
    assert np.allclose(p2, pos)
    assert np.allclose(quat_to_matrix(q2), quat_to_matrix(quat), atol=1e-9)
    _, q_src = from_rep103(pos, quat, convention)
    assert np.allclose(np.linalg.det(quat_to_matrix(q_src)), 1.0)


def test_an_openxr_headset_looking_down_minus_z_looks_along_x() -> None:
    # OpenXR identity: the headset looks along -z with y up; in REP 103 that is x forward, z up.
    pos, quat = to_rep103(np.array([0.0, 1.7, -2.0]), np.array([0.0, 0.0, 0.0, 1.0]), "openxr")
    assert np.allclose(pos, [2.0, 0.0, 1.7])
    assert np.allclose(quat_to_matrix(quat), np.eye(3))
    # Unity: z forward, x right, left-handed: a point to the right is at -y.
    pos, _ = to_rep103(np.array([1.0, 1.7, 2.0]), None, "unity")
    assert np.allclose(pos, [2.0, -1.0, 1.7])
    with pytest.raises(ConventionError, match="expected one of"):
        to_rep103(pos, None, "ue5")


@pytest.mark.parametrize("bag", BAGS)
def test_the_check_names_the_convention_a_stream_is_in(streams, bag: str) -> None:
    same = {"openxr": {"openxr", "steamvr"}, "steamvr": {"openxr", "steamvr"}}
    for actual in CONVENTIONS:
        s = _in_convention(streams[bag], actual)
        for declared in CONVENTIONS:
            report = check(s, declared)
            assert report.ok == (declared in same.get(actual, {actual})), (actual, declared)
        wrong = check(s, "unity" if actual != "unity" else "rep103")
        assert "set convention to" in wrong.verdict or "fits" in wrong.verdict


def test_without_hands_or_walking_mirror_conventions_are_reported_ambiguous(streams) -> None:
    s = _in_convention(streams["bandai_demo_hands"], "openxr")
    head_only = StreamSamples(s.stamps_s, s.positions, s.quats_xyzw)
    report = check(head_only, "openxr")
    assert report.ok and "unity" in report.verdict  # cannot tell without hands or walking
    assert not check(head_only, "rep103").ok
    assert report.head_rate_hz == pytest.approx(30.0, rel=0.01)


def test_calibration_finds_the_floor_of_a_local_space(streams) -> None:
    s = streams["bandai_demo_hands"]
    n = 90  # 3 s
    standing = calibrate(s.stamps_s[:n], s.positions[:n], s.quats_xyzw[:n])
    assert standing.floor_source == "tracking space" and standing.floor_z_m == 0.0
    local = s.positions[:n] - s.positions[0]  # a LOCAL space: origin at the start pose
    cal = calibrate(s.stamps_s[:n], local, s.quats_xyzw[:n], wearer_head_height_m=1.6)
    assert cal.floor_source == "wearer height"
    lifted, _ = cal.apply(local)
    assert np.median(lifted[:, 2]) == pytest.approx(1.6, abs=1e-6)
    turned = calibrate(s.stamps_s[:n], s.positions[:n], s.quats_xyzw[:n], align_forward=True)
    _, q = turned.apply(s.positions[:n], s.quats_xyzw[:n])
    forward = quat_to_matrix(q)[:, :, 0]
    assert abs(np.degrees(np.arctan2(forward[:, 1], forward[:, 0]).mean())) < 10
