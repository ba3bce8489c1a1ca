"""Field-of-view gating of hands that are known in the world (ground truth or device tracking).

Replayed recordings carry every hand in every frame; a headset sees them only inside its field of
view. `FovGate` applies the same visibility rule as the datasets (signals.visibility), using the
head pose nearest in time, so a replayed bag exercises the chain as a headset would.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.signals.visibility import FovConfig, hands_visible


@dataclass
class HeadPoseBuffer:
    """Recent head poses by stamp, for nearest-stamp lookup (a jump back in time clears it).

    Users trim it as their own stream moves on (`discard_before`); `max_age_ns` only bounds
    memory where that stream stops, so a head stream running ahead does not lose the poses the
    slower stream still needs."""

    max_age_ns: int = 10_000_000_000
    _poses: deque[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=deque, init=False)

    def add(self, stamp_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> bool:
        """Store a pose; returns False (and stores nothing) if it is not finite."""
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quat_xyzw))):
            return False
        if np.linalg.norm(quat_xyzw) < 0.5:
            return False
        if self._poses and stamp_ns < self._poses[-1][0]:
            self._poses.clear()
        self._poses.append((stamp_ns, np.asarray(position, float), np.asarray(quat_xyzw, float)))
        self.discard_before(stamp_ns - self.max_age_ns)
        return True

    def discard_before(self, stamp_ns: int) -> None:
        while self._poses and self._poses[0][0] < stamp_ns:
            self._poses.popleft()

    @property
    def newest_stamp_ns(self) -> int | None:
        return self._poses[-1][0] if self._poses else None

    def nearest_with_distance(
        self, stamp_ns: int, tolerance_ns: int
    ) -> tuple[int, np.ndarray, np.ndarray] | None:
        """(|stamp difference|, position, quaternion) of the nearest pose (the earlier on a tie)."""
        i = bisect.bisect_left(self._poses, stamp_ns, key=lambda p: p[0])
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self._poses):
                distance = abs(self._poses[j][0] - stamp_ns)
                if distance <= tolerance_ns and (best is None or distance < best[0]):
                    best = (distance, self._poses[j][1], self._poses[j][2])
        return best

    def nearest(self, stamp_ns: int, tolerance_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        found = self.nearest_with_distance(stamp_ns, tolerance_ns)
        return None if found is None else (found[1], found[2])


@dataclass
class FovGate:
    config: FovConfig = field(default_factory=FovConfig)

    def visible(
        self, head_position: np.ndarray, head_quat_xyzw: np.ndarray, hand_positions: np.ndarray
    ) -> np.ndarray:
        """(3,), (4,), (2, 3) world -> (2,) bool: inside the headset's field of view."""
        rot = quat_to_matrix(np.asarray(head_quat_xyzw, float) / np.linalg.norm(head_quat_xyzw))
        return hands_visible(
            np.asarray(head_position, float), rot, np.asarray(hand_positions, float), self.config
        )
