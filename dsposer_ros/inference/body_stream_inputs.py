"""The body stream's inputs: head poses and imputed windows as they arrive, and the checks and
repairs a window gets before it is generated (numpy only, no rclpy; stamps in ns)."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from dsposer_ros.inference.imputer import ImputedHands


@dataclass(frozen=True)
class HeadPose:
    stamp_ns: int
    position: np.ndarray  # (3,) m, world
    quat_xyzw: np.ndarray  # (4,) unit


@dataclass(frozen=True)
class ImputedWindow:
    stamps_ns: np.ndarray  # (T,) increasing, each a head pose's stamp
    hands: ImputedHands  # (T, 2, D)


def fill_interior(poses: list[HeadPose | None], stamps: np.ndarray) -> list[HeadPose | None]:
    """Head poses this node lost (its reader overflowed while it was busy) between two it has:
    interpolated from those two (position linearly, orientation normalised-linearly), so one lost
    pose does not cost the window; leading and trailing ones stay missing."""
    have = [i for i, p in enumerate(poses) if p is not None]
    if len(have) == len(poses) or len(have) < 2:
        return poses
    out = list(poses)
    for a, b in pairwise(have):
        pa, pb = poses[a], poses[b]
        assert pa is not None and pb is not None
        qb = pb.quat_xyzw if np.dot(pa.quat_xyzw, pb.quat_xyzw) >= 0 else -pb.quat_xyzw
        for i in range(a + 1, b):
            w = (int(stamps[i]) - pa.stamp_ns) / (pb.stamp_ns - pa.stamp_ns)
            q = (1 - w) * pa.quat_xyzw + w * qb
            out[i] = HeadPose(int(stamps[i]), (1 - w) * pa.position + w * pb.position,
                              q / np.linalg.norm(q))  # fmt: skip
    return out


def newest_frames(window: ImputedWindow, n: int) -> ImputedWindow:
    h = window.hands
    hands = ImputedHands(h.mean[-n:], h.aleatoric[-n:], h.epistemic[-n:], h.observed[-n:])
    return ImputedWindow(window.stamps_ns[-n:], hands)


def window_problem(window: ImputedWindow) -> str:
    stamps, hands = window.stamps_ns, window.hands
    if stamps.ndim != 1 or stamps.size == 0:
        return "malformed window (no stamps)"
    if np.any(np.diff(stamps) <= 0):
        return "malformed window (stamps not increasing)"
    shape = (stamps.size, 2)
    if hands.mean.shape[:2] != shape or hands.observed.shape != shape:
        return "malformed window (array sizes)"
    if not all(np.all(np.isfinite(a)) for a in (hands.mean, hands.aleatoric, hands.epistemic)):
        return "window not finite"
    if np.any(hands.aleatoric < 0) or np.any(hands.epistemic < 0):
        return "window with negative variance"
    return ""
