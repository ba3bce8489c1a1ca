"""Rates and latency percentiles over a sliding window (steady times given explicitly)."""

from __future__ import annotations

import pytest

from dsposer_ros.metering import ArrivalTimes, LatencyWindow, RateMeter, format_percentiles


def test_rate_from_the_first_event_then_over_the_window_and_down_to_zero() -> None:
    meter = RateMeter(window_s=5.0)
    assert meter.rate(0.0) == 0.0
    for i in range(31):  # 30 Hz for 1 s
        meter.tick(i / 30)
    assert meter.rate(1.0) == pytest.approx(30.0)
    for i in range(31, 301):  # on to 10 s
        meter.tick(i / 30)
    assert meter.rate(10.0) == pytest.approx(30.0, rel=0.02)
    assert meter.rate(12.5) == pytest.approx(15.0, rel=0.05)  # stopped at 10 s
    assert meter.rate(15.1) == 0.0 and meter.total == 301


def test_latency_percentiles_of_the_window() -> None:
    window = LatencyWindow(window_s=5.0)
    assert window.percentiles(0.0) is None
    for i in range(100):
        window.add(i * 0.01, 0.001 * (i + 1))  # 1..100 ms
    p = window.percentiles(1.0)
    assert p is not None and p.count == 100
    assert p.p50 == pytest.approx(0.0505) and p.p95 == pytest.approx(0.09505) and p.max == 0.1
    assert format_percentiles(p) == "p50 50.5 / p95 95.0 / max 100.0"
    assert window.percentiles(7.0) is None  # all older than the window


def test_arrival_of_the_nearest_stamp_within_tolerance() -> None:
    arrivals = ArrivalTimes(tolerance_ns=10)
    for k in range(5):
        arrivals.arrived(100 * k, now=float(k))
    assert arrivals.arrival(200) == 2.0
    assert arrivals.arrival(305) == 3.0
    assert arrivals.arrival(350) is None  # no head pose near it
    arrivals.arrived(0, now=9.0)  # a bag loop: stamps start again
    assert arrivals.arrival(0) == 9.0 and arrivals.arrival(400) is None
