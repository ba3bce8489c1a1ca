"""`dsposer soak`'s pure parts: the fault schedule, recovery, RSS reading and the verdict (no graph;
the soak itself is a benchmark: dsposer_ros/evaluation/soak.py)."""

from __future__ import annotations

import os
from itertools import pairwise

import pytest

from dsposer_ros.cli import DELEGATED
from dsposer_ros.evaluation import soak_faults as sf
from dsposer_ros.evaluation import soak_trace as st

HZ = 60.0


def test_five_minutes_meet_every_fault_kind_in_the_soak_span() -> None:
    faults = sf.fault_schedule(5 * 60, fault_every_s=60)
    assert {f.kind for f in faults} == set(sf.KINDS)
    times = [f.at_s for f in faults]
    assert times[0] >= sf.WARMUP_S and times[-1] <= 5 * 60 - sf.TAIL_S
    assert all(b - a >= sf.MIN_SPACING_S for a, b in pairwise(times))


def test_an_hour_keeps_the_asked_spacing_and_meets_each_kind_several_times() -> None:
    faults = sf.fault_schedule(60 * 60, fault_every_s=60)
    assert [b.at_s - a.at_s for a, b in pairwise(faults)] == pytest.approx(
        [60.0] * (len(faults) - 1)
    )
    counts = {k: sum(f.kind == k for f in faults) for k in sf.KINDS}
    assert min(counts.values()) >= 6


def test_a_chosen_set_of_kinds_comes_in_turn_and_an_unknown_one_is_refused() -> None:
    faults = sf.fault_schedule(4 * 60, fault_every_s=20, kinds=("burst", "kill_imputation"))
    assert [f.kind for f in faults][:4] == ["burst", "kill_imputation"] * 2
    assert len(faults) == 11
    with pytest.raises(ValueError, match="bursts"):
        sf.fault_schedule(4 * 60, fault_every_s=20, kinds=("bursts",))


def test_a_run_shorter_than_warm_up_and_tail_has_no_faults() -> None:
    assert sf.fault_schedule(30, fault_every_s=60) == []


def _stream(t0: float, t1: float, stamp0: int = 0) -> list[tuple[int, float]]:
    n = round((t1 - t0) * HZ)
    return [(stamp0 + i * 16_666_667, t0 + i / HZ) for i in range(n)]


def test_recovery_is_the_first_steady_body_after_the_end() -> None:
    heads = _stream(0.0, 10.0)
    # bodies 50 ms after their head pose, except for those published in [2, 3.5) s
    bodies = [(s, t + 0.05) for s, t in heads if not 2.0 <= t < 3.5]
    r = sf.recovery_s(3.0, heads, bodies, HZ, horizon_s=5.0)
    assert r == pytest.approx(0.5 + 0.05, abs=1 / HZ + 1e-6)
    assert sf.first_answer_s(3.0, heads, bodies) == pytest.approx(r)


def test_a_lone_body_is_not_recovery_nor_is_a_stamp_answered_before_the_end() -> None:
    heads = _stream(0.0, 10.0)
    lone = [(heads[200][0], heads[200][1] + 0.05)]  # one body at ~3.3 s, then nothing till 6 s
    later = [(s, t + 0.05) for s, t in heads if t >= 6.0]
    r = sf.recovery_s(3.0, heads, lone + later, HZ, horizon_s=6.5)
    assert r == pytest.approx(3.05, abs=1 / HZ + 1e-6)
    assert sf.first_answer_s(3.0, heads, lone + later) == pytest.approx(0.05 + 200 / HZ - 3.0)
    # a backward time jump: the stamps after the end were answered once before the end only
    old = [(s, t) for s, t in _stream(0.0, 3.0)]
    again = [(s, 3.0 + i / HZ) for i, (s, _) in enumerate(old)]
    assert sf.recovery_s(3.0, old + again, [(s, t + 0.01) for s, t in old], HZ, 2.0) is None


def test_no_recovery_within_the_horizon() -> None:
    heads = _stream(0.0, 10.0)
    bodies = [(s, t + 0.05) for s, t in heads if t < 2.0]
    assert sf.recovery_s(3.0, heads, bodies, HZ, horizon_s=5.0) is None


def test_each_stage_is_timed_to_its_first_answer_after_the_end_with_its_backlog() -> None:
    heads = _stream(0.0, 10.0)
    # a burst ending at 3 s: hand detection passes its backlog on at once, imputation answers
    # every other head pose and takes 0.3 s over the 60 it had waiting, the generator 1.2 s
    held = [h for h in heads if 2.0 <= h[1] <= 3.0]  # 61, the one at 3.0 too
    fresh = [h for h in heads if h[1] > 3.0]
    detection = [(s, 3.0 + 0.001 * i) for i, (s, _) in enumerate(held)] + [
        (s, t + 0.02) for s, t in fresh]
    imputation = [(s, 3.0 + 0.3 * i / 30) for i, (s, _) in enumerate(held[::2])] + [
        (s, max(t, 3.3) + 0.02) for s, t in fresh[::2]]
    bodies = [(s, 3.0 + 1.2 * i / 60) for i, (s, _) in enumerate(held)] + [
        (s, max(t, 4.2) + 0.01) for s, t in fresh]
    detection.sort(key=lambda a: a[1])  # arrival order: the backlog's last overlap fresh ones
    assert st.first_fresh_answer(3.0, heads, detection) == (pytest.approx(0.02 + 1 / HZ), 37)
    trace = st.StageTrace.__new__(st.StageTrace)
    trace.arrivals = {"hand_detection": detection, "imputation": imputation[::-1]}
    by = trace.by_stage(3.0, heads, bodies)
    assert list(by) == ["hand_detection", "imputation", "body_generator"]
    assert by["imputation"] == {"first_fresh_s": pytest.approx(0.32), "messages_before": 31}
    assert by["body_generator"] == {"first_fresh_s": pytest.approx(1.21), "messages_before": 61}
    assert st.stage_summary(by) == ("hand_detection 0.04 s (37) -> imputation 0.32 s (31) -> "
                                    "body_generator 1.21 s (61)")
    assert st.first_fresh_answer(3.0, heads, [a for a in detection if a[0] <= held[-1][0]]) == (
        None, 61)


def test_rss_of_this_process_and_of_no_process() -> None:
    rss = sf.rss_mb(os.getpid())
    assert rss is not None and 5.0 < rss < 100_000
    assert sf.rss_mb(2**22 + 12345) is None  # above pid_max's largest value: never a process


def _node(**kw: object) -> dict[str, object]:
    node: dict[str, object] = {"deaths": [], "alive_at_end": True, "internal_errors": {},
                               "rss_mb": {"start": 300.0, "end": 310.0}}  # fmt: skip
    return node | kw


def test_verdict_passes_a_clean_run() -> None:
    faults = [{"kind": k, "at_s": 20.0 + i, "recovery_s": 0.4} for i, k in enumerate(sf.KINDS)]
    assert sf.verdict(faults, {"imputation": _node(), "body_generator": _node()}) == []


def test_verdict_names_each_failure() -> None:
    faults = [
        {"kind": "burst", "at_s": 40.0, "recovery_s": sf.WINDOW_S + 0.1},
        {"kind": "nan_pose", "at_s": 20.0, "recovery_s": None},
        {"kind": "hands_stop", "at_s": 60.0, "recovery_s": sf.WINDOW_S},  # at the limit: fine
    ]
    nodes = {
        "hand_detection": _node(deaths=[1]),
        "imputation": _node(alive_at_end=False),
        "body_generator": _node(rss_mb={"start": 300.0, "end": sf.rss_limit_mb(300.0) + 1}),
        "other": _node(internal_errors={"internal errors (_on_head: KeyError)": 3}),
    }
    problems = sf.verdict(faults, nodes)
    assert len(problems) == 6
    text = "\n".join(problems)
    expected = [
        "hand_detection died",
        "imputation is not running",
        "body_generator RSS grew",
        "3 internal errors",
        "burst at 40 s: recovery",
        "nan_pose at 20 s: no recovery",
    ]
    for part in expected:
        assert part in text
    assert sf.rss_limit_mb(100.0) == pytest.approx(100.0 * 1.2 + 20.0)


def test_soak_is_a_dsposer_command() -> None:
    assert DELEGATED["soak"][0] == "dsposer_ros.evaluation.soak"
