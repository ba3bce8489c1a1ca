"""Rates and latency percentiles over a sliding window (for /diagnostics and `dsposer monitor`).

Times are seconds of a monotonic clock the caller passes in (steady time), so the meters are
exact in tests and independent of a use_sim_time clock. No rclpy.
"""

from __future__ import annotations

import bisect
from collections import deque
from typing import NamedTuple

import numpy as np


class RateMeter:
    """Events per second over the last `window_s` (over the time since the first event while
    that is shorter), so a stream that stops falls to 0 within the window."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self.total = 0
        self._times: deque[float] = deque()
        self._first: float | None = None

    def tick(self, now: float, n: int = 1) -> None:
        if self._first is None:
            self._first = now
        self.total += n
        self._times.extend([now] * n)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] <= now - self.window_s:
            self._times.popleft()

    def rate(self, now: float) -> float:
        if self._first is None:
            return 0.0
        self._trim(now)
        span = min(self.window_s, now - self._first)
        if span <= 0:
            return 0.0
        # The first event opens the span: it is not one of the intervals inside it.
        events = len(self._times) - (1 if now - self._first < self.window_s else 0)
        return max(events, 0) / span


class Percentiles(NamedTuple):
    p50: float
    p95: float
    max: float
    count: int


class LatencyWindow:
    """The last `window_s` of latency samples (s) -> p50 / p95 / max."""

    def __init__(self, window_s: float = 5.0, max_samples: int = 10_000) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque(maxlen=max_samples)

    def add(self, now: float, latency_s: float) -> None:
        self._samples.append((now, latency_s))

    def percentiles(self, now: float) -> Percentiles | None:
        while self._samples and self._samples[0][0] <= now - self.window_s:
            self._samples.popleft()
        if not self._samples:
            return None
        values = np.array([s[1] for s in self._samples])
        p50, p95 = np.percentile(values, [50, 95])
        return Percentiles(float(p50), float(p95), float(values.max()), len(values))


class ArrivalTimes:
    """When each stamp arrived (e.g. each head pose): -> how long ago the nearest one did.

    For a node's own latency: from the arrival of the head pose an output answers to the output.
    Stamps are ns; a stamp farther than `tolerance_ns` from every kept one has no arrival.
    """

    def __init__(self, tolerance_ns: int = 50_000_000, keep: int = 2048) -> None:
        self.tolerance_ns = tolerance_ns
        self.keep = keep
        self._stamps: list[int] = []
        self._times: list[float] = []

    def arrived(self, stamp_ns: int, now: float) -> None:
        if self._stamps and stamp_ns < self._stamps[-1]:
            self._stamps.clear()  # time jumped back (a bag loop): start again
            self._times.clear()
        self._stamps.append(stamp_ns)
        self._times.append(now)
        if len(self._stamps) > 2 * self.keep:
            del self._stamps[: -self.keep], self._times[: -self.keep]

    def arrival(self, stamp_ns: int) -> float | None:
        i = bisect.bisect_left(self._stamps, stamp_ns)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self._stamps):
                distance = abs(self._stamps[j] - stamp_ns)
                if distance <= self.tolerance_ns and (best is None or distance < best[0]):
                    best = (distance, self._times[j])
        return None if best is None else best[1]


def format_percentiles(p: Percentiles | None, scale: float = 1000.0) -> str:
    """'p50 1.2 / p95 3.4 / max 5.6' in ms (scale 1000 from s), or '-'."""
    if p is None:
        return "-"
    return f"p50 {p.p50 * scale:.1f} / p95 {p.p95 * scale:.1f} / max {p.max * scale:.1f}"
