"""Flow control for bag playback: never play further ahead of the graph than it can take.

A player that floods the graph loses messages (queues overflow) and changes what the graph
computes. `LeadLimiter` keeps the bag time the player has played at most `max_lead_ns` ahead of
the graph's answer on one progress topic: the newest header stamp the graph has published there
(the project's nodes stamp their outputs with their inputs' stamps, so an answer says "done up
to here").

A graph does not answer every message at once: the imputation node publishes a window every
stride (20 frames) and, after a gap in the bag, resets its window and never answers the frames
just before the gap. So the lead counts from the newer of the last answer and the end of the last
pause in the bag (a stretch of more than `pause_ns` without a message): frames before a pause
that the graph will never answer cannot hold playback up. `max_lead_ns` must exceed the longest
stretch the graph goes without answering (a stride plus its latency). No rclpy here.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LeadLimiter:
    max_lead_ns: int
    pause_ns: int
    _answered_ns: int | None = field(default=None, init=False)
    _since_ns: int | None = field(default=None, init=False)  # where the lead counts from
    _last_played_ns: int | None = field(default=None, init=False)

    def restart(self) -> None:
        """Bag time starts again (a loop): forget the answers of the last pass."""
        self._answered_ns = self._since_ns = self._last_played_ns = None

    def answered(self, stamp_ns: int) -> None:
        last = self._last_played_ns
        if last is not None and stamp_ns > last + self.max_lead_ns:
            return  # an answer from before a restart, not about this pass
        if self._answered_ns is None or stamp_ns > self._answered_ns:
            self._answered_ns = stamp_ns

    def may_play(self, log_time_ns: int) -> bool:
        if self._last_played_ns is None or log_time_ns - self._last_played_ns > self.pause_ns:
            return True  # the first message, or the first after a pause: the count restarts
        return log_time_ns - self._count_from() <= self.max_lead_ns

    def played(self, log_time_ns: int) -> None:
        if self._last_played_ns is None or log_time_ns - self._last_played_ns > self.pause_ns:
            self._since_ns = log_time_ns
        self._last_played_ns = log_time_ns

    def _count_from(self) -> int:
        assert self._since_ns is not None
        if self._answered_ns is None:
            return self._since_ns
        return max(self._answered_ns, self._since_ns)
