"""Streaming frames for the imputation node: head poses + hand observations -> model windows.

The head arrives densely (30-1000 Hz), the hand observations later and sparser (detection takes
time), on separate topics. `FrameAssembler` turns both into frames on the model's frame rate, and
only the stamps decide which frames exist and which hands they get, never the order or the speed
in which the messages arrive (a bag played as fast as possible gives what it gives at 1x):

- Frames: the head poses nearest to a grid at the model's period (`HeadResampler`).
- Hands: each frame takes the hand observation nearest its stamp (within half a period and 1 ms,
  the earlier on a tie). The hand stream comes in stamp order, one observation per input frame
  whether a hand is seen or not, so its newest stamp is a watermark: once it has reached a
  frame's stamp no nearer observation can come, and the frame is released (unseen if no
  observation was near). So is a frame with an
  observation at most HAND_SLACK_NS before it, while the hand stream's spacing is over twice that:
  no later observation can be nearer, and waiting for the next one would cost a whole hand period
  whenever the head's stamps sit a little after the hands' (a 60 Hz head resampled, clocks).
- Only when the hand stream falls silent (hand detection stalled or dead) for
  `max_hand_latency_s` of steady time are frames that waited that long released as unseen.

A gap longer than `max_gap_s` in the head stream resets the window; frames before it still wait
for their hands, and the reset is released after them. A jump back in time (a bag loop) starts a
new timeline, and may reach the two streams in either order: frames of the old timeline go out
with the hands they have, hands that looped before the heads wait for the heads' new frames, and
hands still on the old timeline are dropped. A stray old hand observation is recognised when the
hands go on to fit the current frames, a stray old head pose when the hands go on for
`max_loop_skew_s` past the heads' jump without jumping themselves; the streams are then back in
step. A burst beyond `max_pending` frames (or hand observations) drops
the oldest. Out-of-order and
duplicate stamps are dropped. Every drop and reset is reported, never raised: a node keeps serving.

`SlidingWindow` keeps the newest T_w frames as the model's arrays and says when a stride is due.
No rclpy here; stamps are integer nanoseconds.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dsposer_ros.inference.head_resampler import HeadResampler, HeadSample
from dsposer_ros.signals.tracking import HeadSignalStream

# How far past half a model period a hand observation still pairs with a frame (see
# FrameAssembler._tolerance_ns).
HAND_SLACK_NS = 1_000_000


@dataclass
class Frame:
    stamp_ns: int
    head_position: np.ndarray  # (3,) metres, world
    head_quat_xyzw: np.ndarray  # (4,) unit quaternion
    hands: np.ndarray | None = None  # (2, D) hand vectors (NaN where not visible)
    visible: np.ndarray | None = None  # (2,) bool
    # Pairing state while the frame waits for its hands.
    arrived_ns: int = 0  # steady clock when the frame was made
    hand_stamp_ns: int | None = None  # stamp of the nearest hand observation so far
    final: bool = False  # no nearer hand observation can come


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
class _Hands:
    stamp_ns: int
    visible: np.ndarray  # (2,) bool
    hands: np.ndarray  # (2, D)
    timeline: int = 0
    near_a_frame: bool = False


@dataclass
class FrameAssembler:
    frame_rate_hz: float = 30.0
    max_hand_latency_s: float = 1.0  # steady time; only while the hand stream is silent
    max_gap_s: float = 0.5
    max_pending: int = 256
    max_loop_skew_s: float = 2.0  # hand stamps past a head jump back: it was no loop
    clock: Callable[[], int] = time.monotonic_ns  # steady clock, ns
    _resampler: HeadResampler = field(init=False)
    _pending: deque[Frame | Reset] = field(default_factory=deque, init=False)
    _hands: deque[_Hands] = field(default_factory=deque, init=False)  # for frames still to come
    _head_timeline: int = field(default=0, init=False)  # jumps back in time so far, per stream
    _hand_timeline: int = field(default=0, init=False)
    _hands_at_head_jump_ns: int | None = field(default=None, init=False)
    _last_head_ns: int | None = field(default=None, init=False)
    _newest_frame_ns: int | None = field(default=None, init=False)
    _hand_watermark_ns: int | None = field(default=None, init=False)
    _last_hand_arrival_ns: int | None = field(default=None, init=False)
    _hand_spacing_ns: int | None = field(default=None, init=False)  # between the last two
    _released_ns: int | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self._resampler = HeadResampler(self.period_ns)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.frame_rate_hz)

    @property
    def _tolerance_ns(self) -> int:
        # Half a period and HAND_SLACK_NS: a head at twice the model rate can put the grid on the
        # head poses between the hands' stamps (after any reset, by chance), every hand then
        # exactly half a period from two frames; the integer periods (16666667 ns at 60 Hz
        # against 33333333 // 2) or a little jitter must not make it match neither
        # (`dsposer soak` found every hand lost for good that way after a NaN stretch).
        return self.period_ns // 2 + HAND_SLACK_NS

    def add_head(self, stamp_ns: int, position: np.ndarray, quat_xyzw: np.ndarray) -> StreamEvents:
        events = StreamEvents()
        position = np.asarray(position, dtype=np.float64)
        quat = np.asarray(quat_xyzw, dtype=np.float64)
        norm = float(np.linalg.norm(quat)) if np.all(np.isfinite(quat)) else 0.0
        if not np.all(np.isfinite(position)) or norm < 0.5 or norm > 1.5:
            events.drops.append("head pose not finite or not a rotation")
            return events
        if self._last_head_ns is not None:
            if stamp_ns < self._last_head_ns - self.period_ns:
                # A new timeline: frames of the old one go out with what they have.
                self._restart_head("time jumped backwards (bag loop or clock reset)", events)
                self._release_all(events)
                self._head_timeline += 1
                self._hands_at_head_jump_ns = self._hand_watermark_ns
                old = [h for h in self._hands if h.timeline != self._head_timeline]
                lost = sum(not h.near_a_frame for h in old)
                events.drops += ["hand observation pending at a jump back in time"] * lost
                self._hands = deque(h for h in self._hands if h.timeline == self._head_timeline)
                self._newest_frame_ns = self._released_ns = None
            elif stamp_ns <= self._last_head_ns:
                events.drops.append("head pose out of order or duplicate")
                return events
            elif stamp_ns - self._last_head_ns > self.max_gap_s * 1e9:
                gap_s = (stamp_ns - self._last_head_ns) / 1e9
                self._restart_head(f"gap of {gap_s:.2f} s in the head stream", events)
        self._last_head_ns = stamp_ns
        skipped_before = self._resampler.skipped
        for sample in self._resampler.add(HeadSample(stamp_ns, position, quat / norm)):
            self._new_frame(sample, events)
        self._count_decimated(skipped_before, events)
        return self._release(events)

    def add_hands(self, stamp_ns: int, visible: np.ndarray, hands: np.ndarray) -> StreamEvents:
        """visible (2,) bool; hands (2, D), ignored where not visible."""
        events = StreamEvents()
        visible = np.asarray(visible, dtype=bool)
        hands = np.asarray(hands, dtype=np.float64)
        if np.any(~np.isfinite(hands[visible])):
            events.drops.append("hand observation not finite")
            return events
        self._last_hand_arrival_ns = self.clock()
        spacing = None
        if self._hand_watermark_ns is not None:
            if stamp_ns < self._hand_watermark_ns - self.period_ns:
                self._hand_timeline += 1  # the hand stream jumped back (a bag loop)
            elif stamp_ns <= self._hand_watermark_ns:
                events.drops.append("hand observation out of order or duplicate")
                return self._release(events)
            else:
                spacing = stamp_ns - self._hand_watermark_ns
        self._hand_watermark_ns = stamp_ns
        self._hand_spacing_ns = spacing
        if self._stray_timeline(stamp_ns):
            self._hand_timeline = self._head_timeline  # not a loop: back in step
        sample = _Hands(
            stamp_ns, visible, np.where(visible[:, None], hands, np.nan), self._hand_timeline
        )
        if self._hand_timeline < self._head_timeline:
            events.drops.append("hand observation of a timeline the head has left (bag loop)")
            return self._release(events)
        if self._hand_timeline > self._head_timeline:
            self._hands.append(sample)  # looped before the head: waits for its new frames
            self._bound_hands(events)
            return self._release(events)
        if self._released_ns is not None and stamp_ns + self._tolerance_ns < self._released_ns:
            # Only after the hand stream was silent for max_hand_latency_s.
            events.drops.append("hand observation too late (its frame was released)")
            return self._release(events)
        for frame in self._pending:
            if isinstance(frame, Frame) and not frame.final:
                self._offer(frame, sample)
                if stamp_ns >= frame.stamp_ns or self._settled(frame):
                    frame.final = True
        self._hands.append(sample)
        self._forget_old_hands(events)
        self._bound_hands(events)
        return self._release(events)

    def expire(self) -> StreamEvents:
        """Release frames that waited `max_hand_latency_s` while no hand observation came.

        Only this call applies the deadline (a node calls it from a timer): a head pose handled
        right after the node itself was busy must not release frames whose hands are queued."""
        return self._release(StreamEvents(), deadline=True)

    def reset(self) -> None:
        self._pending.clear()
        self._hands.clear()
        self._resampler.reset()
        self._last_head_ns = self._newest_frame_ns = self._hand_watermark_ns = None
        self._hand_spacing_ns = None
        self._released_ns = None

    # -- internals -------------------------------------------------------------------------

    def _restart_head(self, reason: str, events: StreamEvents) -> None:
        skipped_before = self._resampler.skipped
        self._resampler.reset()
        self._count_decimated(skipped_before, events)
        self._pending.append(Reset(reason))

    def _count_decimated(self, skipped_before: int, events: StreamEvents) -> None:
        skipped = self._resampler.skipped - skipped_before
        events.skipped += ["head pose decimated to the frame rate"] * skipped

    def _stray_timeline(self, stamp_ns: int) -> bool:
        """Whether the two streams' timelines differ only because of a stray old message."""
        if self._hand_timeline > self._head_timeline:  # hands jumped back, the heads not (yet)
            return any(
                isinstance(f, Frame) and abs(f.stamp_ns - stamp_ns) <= self._tolerance_ns
                for f in self._pending
            )
        if self._hand_timeline < self._head_timeline:  # heads jumped back, the hands not (yet)
            jump = self._hands_at_head_jump_ns
            return jump is None or stamp_ns > jump + self.max_loop_skew_s * 1e9
        return False

    def _bound_hands(self, events: StreamEvents) -> None:
        while len(self._hands) > self.max_pending:
            self._hands.popleft()
            events.drops.append("burst: too many hand observations ahead of the head")

    def _new_frame(self, sample: HeadSample, events: StreamEvents) -> None:
        frame = Frame(
            sample.stamp_ns, sample.position, sample.quat_xyzw,
            arrived_ns=self.clock(),
        )  # fmt: skip
        if self._hand_timeline == self._head_timeline:
            for hand in self._hands:
                self._offer(frame, hand)
            watermark = self._hand_watermark_ns
            reached = watermark is not None and watermark >= frame.stamp_ns
            frame.final = reached or self._settled(frame)
        self._pending.append(frame)
        self._newest_frame_ns = frame.stamp_ns
        self._forget_old_hands(events)
        if sum(isinstance(f, Frame) for f in self._pending) > self.max_pending:
            oldest = next(i for i, f in enumerate(self._pending) if isinstance(f, Frame))
            del self._pending[oldest]
            events.drops.append("burst: too many frames waiting for hands")

    def _settled(self, frame: Frame) -> bool:
        """Its hand observation lies at most HAND_SLACK_NS before it, and the hands come more
        than twice that apart: the next one cannot be nearer."""
        if frame.hand_stamp_ns is None or self._hand_spacing_ns is None:
            return False
        before = frame.stamp_ns - frame.hand_stamp_ns
        return 0 <= before <= HAND_SLACK_NS and self._hand_spacing_ns > 2 * HAND_SLACK_NS

    def _offer(self, frame: Frame, hand: _Hands) -> None:
        """Give the frame this hand observation if it is the nearest so far (earlier on a tie)."""
        distance = abs(hand.stamp_ns - frame.stamp_ns)
        if distance > self._tolerance_ns:
            return
        hand.near_a_frame = True
        best = frame.hand_stamp_ns
        if best is not None and distance >= abs(best - frame.stamp_ns):
            return
        frame.hand_stamp_ns = hand.stamp_ns
        frame.visible = hand.visible.copy()
        frame.hands = hand.hands.copy()

    def _forget_old_hands(self, events: StreamEvents) -> None:
        """Hands too old for any frame still to come (frames come in stamp order)."""
        if self._newest_frame_ns is None or self._hand_timeline != self._head_timeline:
            return
        oldest_useful = self._newest_frame_ns - self._tolerance_ns
        while self._hands and self._hands[0].stamp_ns < oldest_useful:
            if not self._hands.popleft().near_a_frame:
                events.drops.append("hand observation matches no head frame")

    def _release(self, events: StreamEvents, deadline: bool = False) -> StreamEvents:
        now = self.clock()
        latency_ns = int(self.max_hand_latency_s * 1e9)
        arrival = self._last_hand_arrival_ns
        silent = deadline and (arrival is None or now - arrival >= latency_ns)
        while self._pending:
            entry = self._pending[0]
            if isinstance(entry, Frame):
                if not entry.final and not (silent and now - entry.arrived_ns >= latency_ns):
                    break
                self._finish(entry)
            events.ordered.append(self._pending.popleft())
        return events

    def _release_all(self, events: StreamEvents) -> None:
        while self._pending:
            entry = self._pending.popleft()
            if isinstance(entry, Frame):
                self._finish(entry)
            events.ordered.append(entry)

    def _finish(self, frame: Frame) -> None:
        if frame.visible is None:
            frame.visible = np.zeros(2, dtype=bool)
            frame.hands = np.full((2, 1), np.nan)  # not seen: no values
        self._released_ns = frame.stamp_ns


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

    def restart_stride(self) -> None:
        """A due window left out: the next one is due a stride later, as after one published."""
        self._since_last = 0

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """stamps (T,) ns, head (T, 18), hands (T, 2, D), visible (T, 2); restarts the stride."""
        self._since_last = 0
        stamps = np.array([f[0] for f in self._frames], dtype=np.int64)
        head = np.stack([f[1] for f in self._frames]).astype(np.float32)
        hands = np.stack([f[2] for f in self._frames]).astype(np.float32)
        visible = np.stack([f[3] for f in self._frames])
        return stamps, head, hands, visible
