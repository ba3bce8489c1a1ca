"""Log times for a recorder under use_sim_time that do not depend on when it gets to a message.

A recorder's executor takes /clock and data messages in whatever order they became ready; under
load several clock ticks can be taken before the data published between them, so "the clock at
reception" would stamp that data late. Every DDS sample carries its writer's source timestamp
(the publishing process's system clock; one clock for every process on a machine), so the sim
time a message belongs to is the newest /clock tick *published* before it. A message waits
until a tick published after it has arrived (then no earlier tick can still be on its way) or,
at the end of a stream, until `settle_ns` of steady time have passed.

No rclpy here: the recorder node feeds (source timestamp, ...) pairs in and writes what comes out.
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

Item = TypeVar("Item")


@dataclass
class SimLogTimes(Generic[Item]):
    """Pairs each item with the sim time of the newest clock tick published before it."""

    settle_ns: int = 300_000_000
    max_ticks: int = 100_000
    _tick_source: list[int] = field(default_factory=list)
    _tick_sim: list[int] = field(default_factory=list)
    _waiting: deque[tuple[int, int, Item]] = field(default_factory=deque)

    def add_tick(self, source_ns: int, sim_ns: int) -> list[tuple[int, Item]]:
        """A /clock tick; returns the items it settles, as (log time, item) in arrival order."""
        if self._tick_source and source_ns < self._tick_source[-1]:
            # Another clock publisher or a restarted player: its ticks start a new timeline.
            self._tick_source.clear()
            self._tick_sim.clear()
        self._tick_source.append(source_ns)
        self._tick_sim.append(sim_ns)
        if len(self._tick_source) > 2 * self.max_ticks:
            del self._tick_source[: self.max_ticks]
            del self._tick_sim[: self.max_ticks]
        return self._settle(lambda source, _arrived: source < source_ns)

    def add(self, source_ns: int, arrived_ns: int, item: Item) -> list[tuple[int, Item]]:
        """A data message (source timestamp, steady arrival time); returns what is settled."""
        self._waiting.append((source_ns, arrived_ns, item))
        newest = self._tick_source[-1] if self._tick_source else None
        return self._settle(lambda source, _arrived: newest is not None and source < newest)

    def expire(self, now_ns: int) -> list[tuple[int, Item]]:
        """Items that waited `settle_ns` (steady) with no later tick: the stream has ended."""
        return self._settle(lambda _source, arrived: now_ns - arrived >= self.settle_ns)

    def drain(self) -> list[tuple[int, Item]]:
        """Everything still waiting that has a tick before it (on close)."""
        return self._settle(lambda _source, _arrived: True)

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    def _settle(self, ready: Callable[[int, int], bool]) -> list[tuple[int, Item]]:
        out: list[tuple[int, Item]] = []
        while self._waiting and ready(self._waiting[0][0], self._waiting[0][1]):
            source, _arrived, item = self._waiting[0]
            k = bisect.bisect_right(self._tick_source, source) - 1
            if k < 0:
                if not self._tick_source:
                    break  # no clock yet: keep waiting (the recorder holds these)
                k = 0  # published before the first tick we saw: the first valid time
            self._waiting.popleft()
            out.append((self._tick_sim[k], item))
        return out
