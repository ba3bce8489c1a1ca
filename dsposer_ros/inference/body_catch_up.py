"""Which head poses arrived too late for a live body: the body generator's catch-up after a burst.

After a burst (the head stream stalled, then its held-back poses came at once) the generator
holds a backlog of head poses that the imputer's windows reach one by one. Answering the backlog
first (`dsposer soak`, session 18: 95-135 bodies for stale head poses per slow burst, 0.1-0.8 s
after the imputer was past it) keeps the avatar behind for as long as that takes, for bodies no
live consumer shows. So, with `lag_s` > 0, a head pose that *arrived* more than `lag_s` later
(relative to its stamp) than head poses did over the last 30 s, while the stream came over twice
as fast as real time, is late: it gets no body, and a window ending at one is not generated;
both are counted as skips. Head poses that arrived on time are always answered, however late
their windows come (a late body still moves the avatar; none would freeze it). "Arrived" is when
the middleware received the pose (the node passes rmw's received_timestamp), not when a node
that was busy took it from its reader: that backlog is the node's, not the stream's.

None of these marks a head pose late:
- ordinary network or driver lag (the baseline itself);
- a bag played slowly (its stamps advance slower than steady time: not catching up);
- a bag played as fast as possible, hiccups of the player included: the stream is live only
  while its stamps advanced at most LIVE_PACE times as fast as steady time over LIVE_SPAN;
- the first poses of a stream (less than MIN_LIVE_SPAN of history: not known to be live).
No rclpy; steady time and stamps in ns.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

CATCH_UP_PACE = 2.0  # stamps advancing this many times faster than steady time: a backlog
CATCH_UP_SPAN_NS = 200_000_000
LIVE_PACE = 1.5
LIVE_SPAN_NS = 10_000_000_000
MIN_LIVE_SPAN_NS = 1_000_000_000
BASELINE_SPAN_NS = 30_000_000_000  # arrival delays compared with the smallest of this long


@dataclass
class BodyCatchUp:
    lag_s: float = 0.0  # 0: no head pose is late
    _recent: deque[tuple[int, int]] = field(default_factory=deque, init=False)  # (now, stamp)
    _history: deque[tuple[int, int]] = field(default_factory=deque, init=False)  # LIVE_SPAN
    # (now, delay) with increasing delays: the smallest delay of the span is the first.
    _smallest: deque[tuple[int, int]] = field(default_factory=deque, init=False)

    def reset(self) -> None:
        """A new timeline (a jump back in time): its stamps do not compare with the old ones'."""
        self._recent.clear()
        self._history.clear()
        self._smallest.clear()

    def arrived(self, stamp_ns: int, now_ns: int) -> bool:
        """Notes a head pose arriving now; True: it is late (no body for it)."""
        for arrivals, span in ((self._recent, CATCH_UP_SPAN_NS), (self._history, LIVE_SPAN_NS)):
            arrivals.append((now_ns, stamp_ns))
            while arrivals[0][0] < now_ns - span:
                arrivals.popleft()
        delay = now_ns - stamp_ns
        while self._smallest and self._smallest[-1][1] >= delay:
            self._smallest.pop()
        self._smallest.append((now_ns, delay))
        while self._smallest[0][0] < now_ns - BASELINE_SPAN_NS:
            self._smallest.popleft()
        behind = delay - self._smallest[0][1] > self.lag_s * 1e9
        return self.lag_s > 0 and behind and self._catching_up() and self._live()

    def _catching_up(self) -> bool:
        (first_now, first_stamp), (now, stamp) = self._recent[0], self._recent[-1]
        return stamp - first_stamp > CATCH_UP_PACE * (now - first_now)

    def _live(self) -> bool:
        (first_now, first_stamp), (now, stamp) = self._history[0], self._history[-1]
        steady = now - first_now
        return steady >= MIN_LIVE_SPAN_NS and stamp - first_stamp <= LIVE_PACE * steady
