"""Pairing hands known in the world (ground truth, device tracking) with the head pose at their
stamp.

Hands and head poses come on separate topics, each in stamp order, in whatever interleaving the
middleware delivers. `HeadPairing` decides each hand observation's head pose by stamps alone: a
hand waits until the head stream has passed its stamp by the distance of the nearest pose found
(no nearer one can still come), then gets that pose, or none if no pose lies within the tolerance.
Hands are decided in arrival order, so the output keeps the input's order.

A jump back in time (a bag loop) may reach the two streams in either order: hands that jumped
back before the heads did wait for the heads' jump (hands of the old timeline still waiting when
the heads jump are decided with the old poses). A hand stream that jumped back while the heads
went on for `loop_wait_ns` without doing so was not a loop: the hands take the current poses.
`flush` decides every waiting hand with the poses there are (the head stream stopped). No rclpy.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsposer_ros.detection.fov_gate import HeadPoseBuffer

HeadPose = tuple[np.ndarray, np.ndarray]  # position (3,), quaternion xyzw (4,)


@dataclass
class PairingEvents:
    decided: list[tuple[Any, HeadPose | None]] = field(default_factory=list)  # in input order
    drops: list[str] = field(default_factory=list)
    time_jumped: bool = False


@dataclass
class _Waiting:
    stamp_ns: int
    item: Any
    timeline: int


@dataclass
class HeadPairing:
    tolerance_ns: int
    max_waiting: int = 1024
    loop_wait_ns: int = 2_000_000_000
    heads: HeadPoseBuffer = field(default_factory=HeadPoseBuffer)
    _waiting: deque[_Waiting] = field(default_factory=deque, init=False)
    _hand_timeline: int = field(default=0, init=False)
    _head_timeline: int = field(default=0, init=False)
    _last_hand_ns: int | None = field(default=None, init=False)
    _head_when_hands_looped: int | None = field(default=None, init=False)

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    def add_head(self, stamp_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> PairingEvents:
        events = PairingEvents()
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat_xyzw))):
            events.drops.append("head pose not finite")
            return events
        newest = self.heads.newest_stamp_ns
        if newest is not None and stamp_ns < newest:
            events.time_jumped = True
            self._head_timeline += 1
            while self._waiting and self._waiting[0].timeline < self._head_timeline:
                self._decide(self._waiting.popleft(), events, final=True)  # with the old poses
        if not self.heads.add(stamp_ns, position, quat_xyzw):  # clears itself on a jump back
            events.drops.append("head pose not finite")
            return events
        self._decide_waiting(events, final=False)
        return events

    def add_hands(self, stamp_ns: int, item: Any) -> PairingEvents:
        events = PairingEvents()
        if self._last_hand_ns is not None and stamp_ns < self._last_hand_ns - self.tolerance_ns:
            self._hand_timeline += 1
            self._head_when_hands_looped = self.heads.newest_stamp_ns
        self._last_hand_ns = stamp_ns
        self._waiting.append(_Waiting(stamp_ns, item, self._hand_timeline))
        if len(self._waiting) > self.max_waiting:
            self._waiting.popleft()
            events.drops.append("hands waited too long for a head pose")
        self._decide_waiting(events, final=False)
        return events

    def flush(self) -> PairingEvents:
        events = PairingEvents()
        self._decide_waiting(events, final=True)
        return events

    def _decide_waiting(self, events: PairingEvents, final: bool) -> None:
        while self._waiting and self._decide(self._waiting[0], events, final):
            self._waiting.popleft()

    def _decide(self, entry: _Waiting, events: PairingEvents, final: bool) -> bool:
        """Decide one waiting hand; False if it must wait for more head poses."""
        found = self.heads.nearest_with_distance(entry.stamp_ns, self.tolerance_ns)
        if entry.timeline < self._head_timeline:
            final = True  # the heads have left this hand's timeline: no pose of it will come
        elif entry.timeline > self._head_timeline:
            if found is None and not final and not self._hands_looped_alone():
                return False  # the hands looped before the heads did
            self._hand_timeline = self._head_timeline  # back in step (or it was no loop)
            for waiting in self._waiting:
                waiting.timeline = min(waiting.timeline, self._head_timeline)
        # Head poses come in stamp order: once one is this far past the stamp, no pose nearer
        # than the nearest found can still come.
        reach = self.tolerance_ns if found is None else found[0]
        newest = self.heads.newest_stamp_ns
        if not final and (newest is None or newest < entry.stamp_ns + reach):
            return False
        # Later hands have later stamps: poses this old are no use to them.
        self.heads.discard_before(entry.stamp_ns - self.tolerance_ns)
        events.decided.append((entry.item, None if found is None else (found[1], found[2])))
        return True

    def _hands_looped_alone(self) -> bool:
        start, newest = self._head_when_hands_looped, self.heads.newest_stamp_ns
        return start is not None and newest is not None and newest - start > self.loop_wait_ns
