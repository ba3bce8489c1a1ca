"""What a head (and hand) stream looks like, and which convention it is most likely in (numpy).

`dsposer check-input` records ~10 s of a driver's topics and hands them here. For every known
convention (signals.conventions) the stream is read as if it were in that convention and scored
on what holds for any person wearing a headset:
    up      the head's own up axis points up (mean cos to world up near 1)
    height  the head is 1.0-2.2 m above the floor (or near 0 in a LOCAL tracking space)
    hands   the left hand is on the head's left (+y in the head frame), the right on its right,
            mostly in front of the head,
            0.1-1.0 m from the head (mostly below it, but waves exist)
    walk    when the head moves, it mostly moves where it looks (not backwards)
The verdict names the convention that fits; the stream "looks mis-converted" when the one it is
declared in fails a check another convention passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.signals.conventions import CONVENTIONS, to_rep103
from dsposer_ros.signals.headset_calibration import PLAUSIBLE_HEAD_HEIGHT_M

UP_MIN_COS: Final = 0.7
HAND_DISTANCE_M: Final = (0.1, 1.0)
WALK_MIN_SPEED_M_S: Final = 0.3


@dataclass
class StreamSamples:
    """A recorded stream: head stamps (N,) s, positions (N, 3), quaternions (N, 4) xyzw; hands
    optional: wrist positions (M, 2, 3) with visibility (M, 2) at stamps (M,)."""

    stamps_s: np.ndarray
    positions: np.ndarray
    quats_xyzw: np.ndarray
    hand_stamps_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hand_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    hand_visible: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), bool))


@dataclass
class ConventionScore:
    """One reading of the stream. failures: checks it fails; evidence: checks it passes that a
    wrong reading could not pass by chance (standing height, hands, walking, turning)."""

    convention: str
    up_cos: float
    head_height_m: float
    hands_on_their_side: float  # share of visible hand samples on the correct side (nan: none)
    forward_walk: float  # share of moving frames moving forward (nan: did not walk)
    failures: list[str]
    evidence: list[str]

    @property
    def passes(self) -> bool:
        return not self.failures


def _rate(stamps: np.ndarray) -> tuple[float, float]:
    if stamps.size < 2:
        return 0.0, 0.0
    dt = np.diff(np.sort(stamps))
    dt = dt[dt > 0]
    if dt.size == 0:
        return 0.0, 0.0
    return float(1.0 / np.median(dt)), float(np.std(dt) * 1e3)


def _nearest(stamps: np.ndarray, query: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(stamps, query), 1, max(len(stamps) - 1, 1))
    left = np.clip(i - 1, 0, len(stamps) - 1)
    right = np.clip(i, 0, len(stamps) - 1)
    return np.where(np.abs(stamps[left] - query) <= np.abs(stamps[right] - query), left, right)


def _hand_checks(
    s: StreamSamples,
    pos: np.ndarray,
    rot: np.ndarray,
    convention: str,
    failures: list[str],
    evidence: list[str],
) -> float:
    if not (s.hand_visible.any() and len(s.stamps_s)):
        return float("nan")
    hands, _ = to_rep103(s.hand_positions, None, convention)
    k = _nearest(s.stamps_s, s.hand_stamps_s)
    rel = np.einsum("nba,nhb->nha", rot[k], hands - pos[k][:, None, :])  # in the head frame
    vis = s.hand_visible
    side = float(np.stack([rel[:, 0, 1] > 0, rel[:, 1, 1] < 0], axis=1)[vis].mean())
    below = float((hands[..., 2] < pos[k][:, None, 2])[vis].mean())
    front = float((rel[..., 0] > 0)[vis].mean())
    dist = float(np.median(np.linalg.norm(rel, axis=-1)[vis]))
    if side < 0.5:
        failures.append(f"hands on the wrong side ({1 - side:.0%} of samples)")
    elif side > 0.7:
        evidence.append("hands on their side")
    if front < 0.2:
        failures.append(f"hands behind the head ({1 - front:.0%} of samples)")
    elif front > 0.6:
        evidence.append("hands in front")
    if below > 0.6:  # evidence only: a wave or a reach keeps the hands above the head
        evidence.append("hands below the head")
    if not HAND_DISTANCE_M[0] <= dist <= HAND_DISTANCE_M[1]:
        failures.append(f"hands {dist:.2f} m from the head (expected 0.1-1.0)")
    return side


def _motion_checks(
    s: StreamSamples, pos: np.ndarray, rot: np.ndarray, failures: list[str], evidence: list[str]
) -> float:
    if len(s.stamps_s) <= 2:
        return float("nan")
    vel = np.diff(pos, axis=0) / np.maximum(np.diff(s.stamps_s), 1e-6)[:, None]
    moving = np.linalg.norm(vel[:, :2], axis=1) > WALK_MIN_SPEED_M_S
    if np.ptp(pos[:, :2], axis=0).max() > 1.0 and np.std(pos[:, 2]) > 0.3:
        failures.append(
            f"height varies like a horizontal coordinate (std {np.std(pos[:, 2]):.2f} m)"
        )
    yaw = np.unwrap(np.arctan2(rot[:, 1, 0], rot[:, 0, 0]))
    if np.ptp(yaw) > np.radians(45) and rot[:, 2, 2].min() > 0.5:
        evidence.append("up stays up while turning")
    if moving.sum() < 10:
        return float("nan")
    walk = float(((vel[:, :2] * rot[1:, :2, 0]).sum(1) > 0)[moving].mean())
    if walk < 0.5:
        failures.append(f"walks backwards ({1 - walk:.0%} of moving frames)")
    elif walk > 0.7:
        evidence.append("walks forward")
    return walk


def score(s: StreamSamples, convention: str) -> ConventionScore:
    pos, quat = to_rep103(s.positions, s.quats_xyzw, convention)
    rot = quat_to_matrix(quat)
    up_cos = float(rot[:, 2, 2].mean())
    height = float(np.median(pos[:, 2]))
    failures: list[str] = []
    evidence: list[str] = []
    if up_cos < UP_MIN_COS:
        failures.append(f"the head's up axis is not up (mean cos {up_cos:+.2f})")
    lo, hi = PLAUSIBLE_HEAD_HEIGHT_M
    if lo <= height <= hi:
        evidence.append("standing head height")
    elif abs(height) >= 0.5:
        failures.append(f"head height {height:+.2f} m is neither standing nor a LOCAL space")
    side = _hand_checks(s, pos, rot, convention, failures, evidence)
    walk = _motion_checks(s, pos, rot, failures, evidence)
    return ConventionScore(convention, up_cos, height, side, walk, failures, evidence)


@dataclass
class InputReport:
    head_rate_hz: float
    head_jitter_ms: float
    hand_rate_hz: float
    declared: str
    scores: list[ConventionScore]
    verdict: str
    ok: bool

    def lines(self) -> list[str]:
        out = [
            f"head: {self.head_rate_hz:.1f} Hz (jitter {self.head_jitter_ms:.1f} ms)"
            + (f", hands: {self.hand_rate_hz:.1f} Hz" if self.hand_rate_hz else ", no hands"),
        ]
        for sc in self.scores:
            mark = "ok " if sc.passes else "BAD"
            extra = (
                "; ".join(sc.failures)
                if sc.failures
                else "passes: " + (", ".join(sc.evidence) or "nothing decisive")
            )
            out.append(
                f"  [{mark}] as {sc.convention:8s} up cos {sc.up_cos:+.2f}, head "
                f"{sc.head_height_m:+.2f} m, hands on their side {sc.hands_on_their_side:.0%}, "
                f"walks forward {sc.forward_walk:.0%}: {extra}"
            )
        out.append(f"verdict: {self.verdict}")
        return out


def check(s: StreamSamples, declared: str = "rep103") -> InputReport:
    """Score every convention and say whether the declared one fits."""
    rate, jitter = _rate(s.stamps_s)
    hand_rate, _ = _rate(s.hand_stamps_s)
    if len(s.stamps_s) < 10:
        return InputReport(rate, jitter, hand_rate, declared, [], "too few head poses", False)
    scores = [score(s, c) for c in CONVENTIONS]
    mine = next(sc for sc in scores if sc.convention == declared)
    passing = [sc for sc in scores if sc.passes]
    best = max((len(sc.evidence) for sc in passing), default=0)
    likely = [sc.convention for sc in passing if len(sc.evidence) == best]
    same_axes = {"openxr": "steamvr", "steamvr": "openxr"}
    if mine.passes and declared in likely:
        others = [c for c in likely if c not in (declared, same_axes.get(declared))]
        verdict, ok = f"looks right for {declared!r}", True
        if others:
            verdict += (
                f" (as consistent with {', '.join(others)}: walk, turn or show hands to tell)"
            )
    elif mine.passes:
        verdict = (
            f"declared {declared!r} is possible, but the stream fits {' / '.join(likely)} better "
            f"({', '.join(next(sc for sc in passing if sc.convention == likely[0]).evidence)})"
        )
        ok = False
    elif passing:
        verdict = (
            f"looks MIS-CONVERTED: declared {declared!r} fails ({'; '.join(mine.failures)}); "
            f"the stream fits {' / '.join(likely)}: set convention to {likely[0]!r}"
        )
        ok = False
    else:
        verdict, ok = "fits no known convention: check the driver's output", False
    return InputReport(rate, jitter, hand_rate, declared, scores, verdict, ok)


def samples_from_bag(
    path: str, head_topic: str = "/hmd/pose", hands_topic: str = "/ground_truth/hands",
    max_seconds: float | None = None,
) -> StreamSamples:
    """The head and hand streams of a bag (tests synthesise driver streams from them)."""
    from dsposer_ros.bags.reader import BagReader

    head: list[list[float]] = []
    hands: list[tuple[float, list[list[float]], list[bool]]] = []
    for m, msg in BagReader(path).decoded([head_topic, hands_topic]):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if max_seconds is not None and head and t - head[0][0] > max_seconds:
            break
        if m.topic == head_topic:
            p, o = msg.pose.position, msg.pose.orientation
            head.append([t, p.x, p.y, p.z, o.x, o.y, o.z, o.w])
        else:
            sides = (msg.left, msg.right)
            xyz = [[h.wrist_pose.position.x, h.wrist_pose.position.y, h.wrist_pose.position.z]
                   for h in sides]  # fmt: skip
            hands.append((t, xyz, [bool(h.visible) for h in sides]))
    h = np.asarray(head, dtype=np.float64).reshape(-1, 8)
    return StreamSamples(
        h[:, 0], h[:, 1:4], h[:, 4:8],
        np.array([x[0] for x in hands]), np.array([x[1] for x in hands]).reshape(-1, 2, 3),
        np.array([x[2] for x in hands], dtype=bool).reshape(-1, 2),
    )  # fmt: skip
