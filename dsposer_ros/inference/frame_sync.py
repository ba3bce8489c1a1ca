"""Streaming frames for the imputation node: head poses + hand observations -> model windows.

The head arrives densely (30-1000 Hz), the hand observations later and sparser (detection takes
time). `FrameAssembler` turns both into frames on the model's frame rate: each accepted head pose
opens a frame, the hand observation with the nearest stamp (within half a period) joins it, and a
frame is released once its hands arrived or once the head has moved on by `max_hand_latency_s`
(the hands then count as not seen). Out-of-order and duplicate stamps are dropped, a gap longer
than `max_gap_s` or a jump back in time (a bag loop) resets, and a burst beyond `max_pending`
frames drops the oldest. Every drop and reset is reported, never raised: a node keeps serving.

`SlidingWindow` keeps the newest T_w frames as the model's arrays and says when a stride is due.
No rclpy here; stamps are integer nanoseconds.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from dsposer_ros.signals.tracking import HeadSignalStream


@dataclass
class Frame:
    stamp_ns: int
    head_position: np.ndarray  # (3,) metres, world
    head_quat_xyzw: np.ndarray  # (4,) unit quaternion
    hands: np.ndarray | None = None  # (2, D) hand vectors (NaN where not visible)
    visible: np.ndarray | None = None  # (2,) bool


@dataclass(frozen=True)
class Reset:
    """The window must start again here (frames before it and after it do not connect)."""

    reason: str


@dataclass
class StreamEvents:
    """What one call produced, in order: frames ready (stamp order) and resets; plus drops
    (inputs lost: a problem) and skips (inputs left out by design: decimation)."""

    ordered: list[Frame | Reset] = field(default_factory=list)
    drops: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    @property
    def frames(self) -> list[Frame]:
        return [e for e in self.ordered if isinstance(e, Frame)]

    @property
    def resets(self) -> list[str]:
        return [e.reason for e in self.ordered if isinstance(e, Reset)]


@dataclass
class FrameAssembler:
    frame_rate_hz: float = 30.0
    max_hand_latency_s: float = 0.2
    max_gap_s: float = 0.5
    max_pending: int = 256
    _pending: deque[Frame] = field(default_factory=deque, init=False)
    _early_hands: deque[tuple[int, np.ndarray, np.ndarray]] = field(
        default_factory=deque, init=False
    )
    _last_head_ns: int | None = field(default=None, init=False)
    _last_frame_ns: int | None = field(default=None, init=False)
    _last_released_ns: int | None = field(default=None, init=False)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.frame_rate_hz)

    def reset(self) -> None:
        self._pending.clear()
        self._early_hands.clear()
        self._last_head_ns = self._last_frame_ns = self._last_released_ns = None

    def add_head(self, stamp_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> StreamEvents:
        events = StreamEvents()
        position = np.asarray(position, dtype=np.float64)
        quat = np.asarray(quat_xyzw, dtype=np.float64)
        norm = float(np.linalg.norm(quat)) if np.all(np.isfinite(quat)) else 0.0
        if not np.all(np.isfinite(position)) or norm < 0.5 or norm > 1.5:
            events.drops.append("head pose not finite or not a rotation")
            return events
        quat = quat / norm
        if self._last_head_ns is not None:
            if stamp_ns < self._last_head_ns - self.period_ns:
                events.ordered.append(Reset("time jumped backwards (bag loop or clock reset)"))
                events.drops += ["frame pending at a jump back in time"] * len(self._pending)
                hands = len(self._early_hands) + sum(f.visible is not None for f in self._pending)
                events.drops += ["hand observation pending at a jump back in time"] * hands
                self.reset()
            elif stamp_ns <= self._last_head_ns:
                events.drops.append("head pose out of order or duplicate")
                return events
        self._last_head_ns = stamp_ns
        if self._last_frame_ns is not None:
            since = stamp_ns - self._last_frame_ns
            if since < 0.75 * self.period_ns:
                events.skipped.append("head pose decimated to the frame rate")
                return self._release(events)
            if since > self.max_gap_s * 1e9:
                self._flush(events)
                events.ordered.append(Reset(f"gap of {since / 1e9:.2f} s in the head stream"))
                self.reset()
                self._last_head_ns = stamp_ns
        frame = Frame(stamp_ns, position, quat)
        self._pending.append(frame)
        self._last_frame_ns = stamp_ns
        events.drops += ["hand observation matches no head frame"] * self._attach_early_hands(frame)
        if len(self._pending) > self.max_pending:
            self._pending.popleft()
            events.drops.append("burst: too many frames waiting for hands")
        return self._release(events)

    def add_hands(self, stamp_ns: int, visible: np.ndarray, hands: np.ndarray) -> StreamEvents:
        """visible (2,) bool; hands (2, D), ignored where not visible."""
        events = StreamEvents()
        visible = np.asarray(visible, dtype=bool)
        hands = np.asarray(hands, dtype=np.float64)
        if np.any(~np.isfinite(hands[visible])):
            events.drops.append("hand observation not finite")
            return events
        if self._last_released_ns is not None and stamp_ns <= self._last_released_ns:
            events.drops.append("hand observation too late or out of order")
            return events
        frame = self._nearest_pending(stamp_ns)
        if frame is None:
            if self._last_frame_ns is None or stamp_ns > self._last_frame_ns:
                self._early_hands.append((stamp_ns, visible, hands))
                while len(self._early_hands) > self.max_pending:
                    self._early_hands.popleft()
                    events.drops.append("burst: too many hand observations ahead of the head")
            else:
                events.drops.append("hand observation matches no head frame")
            return events
        if frame.visible is not None:
            events.drops.append("duplicate hand observation for a frame")
            return events
        _attach(frame, visible, hands)
        return self._release(events)

    def _nearest_pending(self, stamp_ns: int) -> Frame | None:
        tolerance = self.period_ns // 2
        best = min(self._pending, key=lambda f: abs(f.stamp_ns - stamp_ns), default=None)
        if best is None or abs(best.stamp_ns - stamp_ns) > tolerance:
            return None
        return best

    def _attach_early_hands(self, frame: Frame) -> int:
        """-> how many early hand observations were discarded (no frame for them)."""
        tolerance = self.period_ns // 2
        keep: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        for stamp, visible, hands in self._early_hands:
            if abs(stamp - frame.stamp_ns) <= tolerance and frame.visible is None:
                _attach(frame, visible, hands)
            elif stamp > frame.stamp_ns:
                keep.append((stamp, visible, hands))
        discarded = len(self._early_hands) - len(keep) - (frame.visible is not None)
        self._early_hands = keep
        return discarded

    def _release(self, events: StreamEvents) -> StreamEvents:
        deadline = None if self._last_head_ns is None else (
            self._last_head_ns - int(self.max_hand_latency_s * 1e9)
        )
        while self._pending:
            frame = self._pending[0]
            if frame.visible is None and (deadline is None or frame.stamp_ns > deadline):
                break
            events.ordered.append(self._finish(self._pending.popleft()))
        return events

    def _flush(self, events: StreamEvents) -> None:
        while self._pending:
            events.ordered.append(self._finish(self._pending.popleft()))

    def _finish(self, frame: Frame) -> Frame:
        if frame.visible is None:
            frame.visible = np.zeros(2, dtype=bool)
            frame.hands = np.full((2, 1), np.nan)  # not seen: no values
        self._last_released_ns = frame.stamp_ns
        return frame


def _attach(frame: Frame, visible: np.ndarray, hands: np.ndarray) -> None:
    frame.visible = visible.copy()
    frame.hands = np.where(visible[:, None], hands, np.nan)


@dataclass
class SlidingWindow:
    """The newest `length` frames as model arrays; an inference is due every `stride` frames."""

    length: int
    stride: int
    hand_dimensions: int
    min_frames: int = 1
    _head: HeadSignalStream = field(default_factory=HeadSignalStream, init=False)
    _frames: deque[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = field(init=False)
    _since_last: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self._frames = deque(maxlen=self.length)

    def __len__(self) -> int:
        return len(self._frames)

    def reset(self) -> None:
        self._frames.clear()
        self._head.reset()
        self._since_last = 0

    def push(self, frame: Frame) -> None:
        if frame.hands is None or frame.visible is None:
            raise ValueError("SlidingWindow.push needs a finished frame (FrameAssembler output)")
        head = self._head.update(frame.head_position, frame.head_quat_xyzw)
        hands = np.zeros((2, self.hand_dimensions))
        d = min(self.hand_dimensions, frame.hands.shape[-1])
        hands[:, :d] = np.nan_to_num(frame.hands[:, :d])
        self._frames.append((frame.stamp_ns, head, hands, frame.visible.copy()))
        self._since_last += 1

    def due(self) -> bool:
        return len(self._frames) >= self.min_frames and self._since_last >= self.stride

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """stamps (T,) ns, head (T, 18), hands (T, 2, D), visible (T, 2); restarts the stride."""
        self._since_last = 0
        stamps = np.array([f[0] for f in self._frames], dtype=np.int64)
        head = np.stack([f[1] for f in self._frames]).astype(np.float32)
        hands = np.stack([f[2] for f in self._frames]).astype(np.float32)
        visible = np.stack([f[3] for f in self._frames])
        return stamps, head, hands, visible
