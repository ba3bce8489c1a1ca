"""Field-of-view gating of hands that are known in the world (ground truth or device tracking).

Replayed recordings carry every hand in every frame; a headset sees them only inside its field of
view. `FovGate` applies the same visibility rule as the datasets (signals.visibility), using the
head pose nearest in time, so a replayed bag exercises the chain as a headset would.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.signals.visibility import FovConfig, hands_visible


@dataclass
class HeadPoseBuffer:
    """Recent head poses by stamp, for nearest-stamp lookup (a jump back in time clears it)."""

    max_age_ns: int = 2_000_000_000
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
        while self._poses and self._poses[-1][0] - self._poses[0][0] > self.max_age_ns:
            self._poses.popleft()
        return True

    @property
    def newest_stamp_ns(self) -> int | None:
        return self._poses[-1][0] if self._poses else None

    def nearest(self, stamp_ns: int, tolerance_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        best = min(self._poses, key=lambda p: abs(p[0] - stamp_ns), default=None)
        if best is None or abs(best[0] - stamp_ns) > tolerance_ns:
            return None
        return best[1], best[2]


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
