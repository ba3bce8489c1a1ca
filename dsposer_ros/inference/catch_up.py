"""Which live windows to leave out while the imputation node catches up on a backlog.

In live mode (a window every frame) the body generator keeps only the newest window, so while
the node works through a backlog (a burst of held-back input, a stall flushed at once) every
window but the newest is computed for nothing, and the frames published after the backlog wait
for that work (`dsposer soak`: ~0.4 core-seconds per 200-pose burst at 60 Hz, on 2 cores shared
with the generator). A node cannot see the messages still queued in its readers, so the backlog
is read from the released frames themselves: a frame is *behind* when its stamp is older,
relative to the steady clock, than the frames of the last 30 s were at their release,
and the node is *catching up* when recent frames' stamps advance much faster than steady time.

Both must hold (or a newer frame came with this one), so none of these leaves a window out:
- ordinary hand-detection lag (the frames are not behind by `lag_s`);
- a bag played as fast as possible (its stamps run ahead of the clock: never behind);
- a bag played slowly, or frames released by the hand-stall deadline (the stamps advance at
  real speed or slower: no catching up; of the frames one deadline releases together, the
  newest gets its window).
At most `max_skip` windows in a row are left out, so a sustained overload still publishes
every (max_skip + 1)-th frame's window. No rclpy; steady time and stamps in ns.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

# Stamps advancing this many times faster than steady time: a backlog being worked through.
CATCH_UP_SPEED = 2.0
# The releases the speed is read from (steady time).
SPEED_SPAN_NS = 200_000_000
# How far back a frame's delay is compared with the smallest (a frame that was not behind):
# longer than any hold-up a backlog comes from.
BASELINE_SPAN_NS = 30_000_000_000


@dataclass
class CatchUp:
    lag_s: float = 0.0  # 0: never leave a window out
    max_skip: int = 10
    _recent: deque[tuple[int, int]] = field(default_factory=deque, init=False)  # (now, stamp)
    # (now, delay) with increasing delays: the smallest delay of the span is the first.
    _smallest: deque[tuple[int, int]] = field(default_factory=deque, init=False)
    _skipped_in_a_row: int = field(default=0, init=False)

    def reset(self) -> None:
        """A new timeline: its stamps do not compare with the old ones'. Called by skip() when
        the stamps go back (a bag loop, a clock reset); a gap or a jump forward keeps the
        clock, and with it the delays to compare with (frames lost in a burst leave a gap,
        which resets the window but not this)."""
        self._recent.clear()
        self._smallest.clear()
        self._skipped_in_a_row = 0

    def skip(self, stamp_ns: int, now_ns: int, superseded: bool = False) -> bool:
        """Whether the window ending at this frame, released now, is left out; `superseded`:
        a newer frame was released with it (one call of the frame assembler)."""
        if self._recent and stamp_ns < self._recent[-1][1]:
            self.reset()
        delay = now_ns - stamp_ns
        self._remember(now_ns, stamp_ns, delay)
        if self.lag_s <= 0 or self._skipped_in_a_row >= self.max_skip:
            self._skipped_in_a_row = 0
            return False
        behind = delay - self._smallest[0][1] > self.lag_s * 1e9
        if superseded or (behind and self._catching_up(now_ns, stamp_ns)):
            self._skipped_in_a_row += 1
            return True
        self._skipped_in_a_row = 0
        return False

    def _remember(self, now_ns: int, stamp_ns: int, delay: int) -> None:
        self._recent.append((now_ns, stamp_ns))
        while self._recent[0][0] < now_ns - SPEED_SPAN_NS:
            self._recent.popleft()
        while self._smallest and self._smallest[-1][1] >= delay:
            self._smallest.pop()
        self._smallest.append((now_ns, delay))
        while self._smallest[0][0] < now_ns - BASELINE_SPAN_NS:
            self._smallest.popleft()

    def _catching_up(self, now_ns: int, stamp_ns: int) -> bool:
        # From earlier releases only: frames released together (a hand stall's deadline
        # releases a tick's worth at once) say nothing about the speed.
        earlier = next((r for r in self._recent if r[0] < now_ns), None)
        if earlier is None:
            return False
        first_now, first_stamp = earlier
        return stamp_ns - first_stamp > CATCH_UP_SPEED * (now_ns - first_now)
