"""Recorder log times under use_sim_time come from publication order, not from processing order."""

from __future__ import annotations

from dsposer_ros.bags.sim_log_time import SimLogTimes

SEC = 1_000_000_000


def test_ticks_taken_before_their_data_do_not_stamp_it_late() -> None:
    times: SimLogTimes[str] = SimLogTimes()
    # Published: tick 10 (t=1), a (t=2), tick 11 (t=3), b (t=4), tick 12 (t=5).
    # Taken by a busy executor: all three ticks first, then a and b.
    assert times.add_tick(1, 10 * SEC) == []
    assert times.add_tick(3, 11 * SEC) == []
    assert times.add_tick(5, 12 * SEC) == []
    assert times.add(2, 0, "a") == [(10 * SEC, "a")]
    assert times.add(4, 0, "b") == [(11 * SEC, "b")]


def test_data_waits_for_a_later_tick_then_settles() -> None:
    times: SimLogTimes[str] = SimLogTimes()
    times.add_tick(1, 10 * SEC)
    # Its own tick (published at 3) may still be on its way: it waits.
    assert times.add(4, 100, "b") == []
    assert times.add_tick(3, 11 * SEC) == []  # published before b, taken after it
    assert times.add_tick(5, 12 * SEC) == [(11 * SEC, "b")]


def test_end_of_stream_settles_after_the_settle_time() -> None:
    times: SimLogTimes[str] = SimLogTimes(settle_ns=50)
    times.add_tick(1, 10 * SEC)
    assert times.add(2, 1000, "last") == []
    assert times.expire(1040) == []
    assert times.expire(1050) == [(10 * SEC, "last")]


def test_before_the_first_tick_waits_then_gets_the_first_valid_time() -> None:
    times: SimLogTimes[str] = SimLogTimes()
    assert times.add(1, 0, "early") == []
    assert times.expire(10**12) == []  # no clock at all: nothing to stamp it with
    assert times.waiting == 1
    assert times.add_tick(5, 10 * SEC) == [(10 * SEC, "early")]


def test_a_restarted_clock_publisher_starts_a_new_timeline() -> None:
    times: SimLogTimes[str] = SimLogTimes()
    times.add_tick(100, 50 * SEC)
    times.add_tick(10, 10 * SEC)  # a new player whose first tick is older on the wall clock
    times.add_tick(30, 11 * SEC)
    assert times.add(20, 0, "x") == [(10 * SEC, "x")]
