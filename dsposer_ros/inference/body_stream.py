"""Streaming bodies for the body generator node: head poses + imputed windows -> one body for
every head pose (numpy only, no rclpy; stamps are integer nanoseconds).

The imputer's windows are made of head-pose stamps (its frames at the model's 30 fps are chosen
head poses), published every stride frames (20 offline, 1 live). For each window:

1. It waits until the head stream has reached its newest stamp (the two topics may arrive in
   either order); the head poses of its stamps give the head features as the imputer computed
   them (inference/body_window.py). Head poses missing inside it (lost in a full reader) are
   interpolated from their neighbours; a window reaching back before the oldest head pose held
   (a restart, a burst's oldest lost) is generated from its newest frames that have them (at
   least `min_frames`); one without enough of them is dropped.
2. The generator makes the bodies of its frames, given the previous window's context and the
   number of frames the window moved since (its `shift`); with `blend_frames` the disagreement at
   the border with what was already published is faded out (body_window.blend_border).
3. Every head pose not yet answered whose stamp is covered by the window, i.e. up to half a model
   period past its newest frame, gets the body of the nearest frame (the earlier on a tie),
   *carried with the head*: moved so that the head joint sits on this head pose (rotations and
   spread as the frame's). A head pose that arrives later and is still covered is answered at
   once from the newest window. At 60 or 90 Hz that is one body per head pose from 30 fps
   models; offline, bodies come in groups of a stride; live (stride 1) one per frame.

Live (`catch_up_lag_s` > 0), head poses that arrived late in a burst get no body and a window
ending at one is not generated (inference/body_catch_up.py), counted as skips.

Head poses no window will cover (those between the imputer's last window and a gap where it
resets, or before the first window) are dropped when a window passes them. A time jump back
(bag loop, clock reset) resets everything. Every drop is a reason in the returned events, never
an exception: the node keeps serving.

Border jumps: the largest joint displacement between consecutive published bodies of
consecutive model frames is kept apart for transitions between windows ("border") and within one
("inside"), so the continuity between windows is measured on the stream itself.
"""

from __future__ import annotations

import bisect
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.errors import DsposerError
from dsposer_ros.inference.body_catch_up import BodyCatchUp
from dsposer_ros.inference.body_generator import BodyWindowGenerator
from dsposer_ros.inference.body_stream_inputs import (
    HeadPose,
    ImputedWindow,
    fill_interior,
    newest_frames,
    window_problem,
)
from dsposer_ros.inference.body_window import (
    WindowBodies,
    blend_border,
    generate_window,
    window_head_features,
)
from dsposer_ros.signals.one_euro import OneEuroFilter
from dsposer_ros.signals.rate_slots import RateSlots


@dataclass(frozen=True)
class Body:
    """The body answering the head pose of `stamp_ns`, carried from model frame `frame_ns`."""

    stamp_ns: int
    joints_m: np.ndarray  # (22, 3) world
    rotations: np.ndarray  # (22, 3, 3) global
    position_std_m: np.ndarray  # (22,)
    num_samples: int
    frame_ns: int
    window: int  # serial number of the window it came from


@dataclass
class BodyEvents:
    bodies: list[Body] = field(default_factory=list)
    drops: list[str] = field(default_factory=list)
    # Left out by design, not lost: head poses before the first window after an imputer reset
    # (the imputer answers none of them either: they are counted, not warned about).
    skips: list[str] = field(default_factory=list)
    resets: list[str] = field(default_factory=list)
    generation_s: list[float] = field(default_factory=list)  # steady time of each generate()


@dataclass
class _Pending:
    window: ImputedWindow
    arrived_s: float


@dataclass
class BodyStream:
    generator: BodyWindowGenerator
    offsets_m: np.ndarray  # (22, 3) the wearer's bones
    frame_rate_hz: float = 30.0
    blend_frames: int = 0
    history_s: float = 5.0  # head poses kept for windows still to come
    max_pending_windows: int = 8
    max_head_wait_s: float = 1.0  # steady time a window waits for its head poses, once stalled
    rng: np.random.Generator | None = None
    clock: Callable[[], float] = time.monotonic
    # How far (in model periods) past a window's newest frame a head pose is answered from it,
    # at once: 0.5 = the nearest model frame (offline, best); more (live: 0.75) answers head
    # poses between model frames on arrival with the newest body carried with the head, instead
    # of waiting a period for the next frame's window.
    carry_ahead: float = 0.5
    # Optional causal smoothing of the published joints relative to the head joint (the head
    # stays on the headset): independent diffusion samples flicker from frame to frame.
    smoothing: OneEuroFilter | None = None
    # A window reaching back before the oldest head pose held (a restart) is generated from its
    # newest frames that have head poses, if at least this many (the imputer's min_frames).
    min_frames: int = 10
    # Generate each window given the previous one's codes (the paper's overlap; default). False:
    # every window afresh (bench_body_stream --no-context: at stride 1 better on two of three
    # bundled bags, worse on one; under evaluation, issue 10).
    chain_context: bool = True
    # Live: head poses that arrived in a burst this much later than usual get no body, nor does a
    # window ending at one (inference/body_catch_up.py); 0: off.
    catch_up_lag_s: float = 0.0
    # At most this many bodies a second (0: one for every head pose): above it a head pose in
    # the same 1 / max_body_rate_hz slot of time as the last body gets none (a skip), so a
    # 250 Hz - 1 kHz head stream costs what this rate costs instead of outrunning the node.
    max_body_rate_hz: float = 0.0
    _catch_up: BodyCatchUp = field(init=False)
    _slots: RateSlots = field(init=False)
    _late: set[int] = field(default_factory=set, init=False)  # stamps of late head poses held
    _heads: list[HeadPose] = field(default_factory=list, init=False)  # stamp order
    _stamps: list[int] = field(default_factory=list, init=False)
    _pending: deque[_Pending] = field(default_factory=deque, init=False)
    _last: WindowBodies | None = field(default=None, init=False)  # its newest frames' bodies
    _last_stamps: np.ndarray | None = field(default=None, init=False)  # all its frames
    _window_serial: int = field(default=0, init=False)
    _published_ns: int | None = field(default=None, init=False)  # newest head pose answered
    _last_body: Body | None = field(default=None, init=False)
    _last_head_arrival_s: float = field(default=0.0, init=False)
    border_jumps_m: deque[float] = field(default_factory=lambda: deque(maxlen=10_000), init=False)
    inside_jumps_m: deque[float] = field(default_factory=lambda: deque(maxlen=10_000), init=False)

    def __post_init__(self) -> None:
        self._catch_up = BodyCatchUp(self.catch_up_lag_s)
        self._slots = RateSlots(self.max_body_rate_hz)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.frame_rate_hz)

    @property
    def _ahead_ns(self) -> int:
        return int(self.carry_ahead * self.period_ns)

    # -- inputs ----------------------------------------------------------------------------

    def add_head(self, pose: HeadPose, received_ns: int = 0) -> BodyEvents:
        """received_ns: when the middleware received it (any clock that advances as steady time
        does; 0: now): a pose this node takes late because it was busy did not arrive late."""
        events = BodyEvents()
        self._last_head_arrival_s = self.clock()
        if self._stamps:
            newest = self._stamps[-1]
            if pose.stamp_ns < newest - self.period_ns:
                self._reset("time jumped backwards (bag loop or clock reset)", events)
            elif pose.stamp_ns <= newest:
                events.drops.append("head pose out of order or duplicate")
                return events
        self._heads.append(pose)
        self._stamps.append(pose.stamp_ns)
        if self._catch_up.arrived(pose.stamp_ns, received_ns or self._now_ns()):
            self._late.add(pose.stamp_ns)
        self._trim(events)
        if self._last is not None and self._covered(pose.stamp_ns, self._last):
            self._answer(self._last, [pose], events, self._first_covered(self._last_stamps))
        self._process_ready(events)
        return events

    def add_window(self, window: ImputedWindow) -> BodyEvents:
        events = BodyEvents()
        problem = window_problem(window)
        if problem:
            events.drops.append(problem)
            return events
        self._pending.append(_Pending(window, self.clock()))
        while len(self._pending) > self.max_pending_windows:
            oldest = self._pending.popleft().window
            # Live windows overlap: the next one waiting covers the oldest one's frames, so those
            # head poses still get a body from it; only frames it does not reach are lost.
            s = oldest.stamps_ns
            open_frames = s if self._published_ns is None else s[s > self._published_ns]
            if not (open_frames < self._first_covered(self._pending[0].window.stamps_ns)).any():
                events.skips.append("window superseded while waiting for its head poses")
            else:
                events.drops.append("burst: windows waiting for their head poses")
        self._process_ready(events)
        return events

    def expire(self) -> BodyEvents:
        """Windows that waited max_head_wait_s while no head pose came: the head stream has
        stopped short of them; their missing head poses will not come."""
        events = BodyEvents()
        now = self.clock()
        if now - self._last_head_arrival_s < self.max_head_wait_s:
            return events
        while self._pending and now - self._pending[0].arrived_s >= self.max_head_wait_s:
            self._pending.popleft()
            events.drops.append("window without its head poses (head stream stopped)")
        return events

    def reset(self) -> None:
        self._heads.clear()
        self._stamps.clear()
        self._pending.clear()
        self._last = None
        self._last_stamps = None
        self._published_ns = None
        self._last_body = None
        self._catch_up.reset()
        self._slots.reset()
        self._late.clear()
        if self.smoothing is not None:
            self.smoothing.reset()

    # -- windows ---------------------------------------------------------------------------

    def _process_ready(self, events: BodyEvents) -> None:
        while self._pending and self._stamps:
            window = self._pending[0].window
            if int(window.stamps_ns[-1]) > self._stamps[-1]:
                return  # its newest head pose has not arrived yet
            self._pending.popleft()
            self._process(window, events)

    def _process(self, window: ImputedWindow, events: BodyEvents) -> None:
        stamps = window.stamps_ns
        if self._last is not None and stamps[-1] <= self._last.stamps_ns[-1]:
            events.drops.append("window out of order or duplicate")
            return
        if int(stamps[-1]) in self._late:
            events.skips.append("window ending at a late head pose (catching up)")
            return
        poses = [self._pose_at(int(s)) for s in stamps]
        poses = fill_interior(poses, stamps)
        missing = [i for i, p in enumerate(poses) if p is None]
        after = len(stamps) - 1 - missing[-1] if missing else len(stamps)
        if missing and after >= self.min_frames:
            # Head poses this node never had: it (re)started inside the window, or its reader lost
            # the oldest of a burst. Generate the frames after the last of them, as the imputer
            # does after its own start, rather than drop windows for a whole window's length
            # (`dsposer soak`: 1.37 s without a body after a restart; 0.9-1.6 s after a burst).
            window = newest_frames(window, after)
            stamps, poses = window.stamps_ns, poses[-after:]
        elif missing:
            events.drops.append("window without its head poses")
            return
        positions = np.stack([p.position for p in poses])
        quats = np.stack([p.quat_xyzw for p in poses])
        prev = self._frame_before(int(stamps[0]))
        head = window_head_features(
            positions, quats, *((prev.position, prev.quat_xyzw) if prev else (None, None))
        )
        context, shift = None, 0
        if self._last is not None and self.chain_context:
            index = np.flatnonzero(stamps == self._last.stamps_ns[-1])
            if index.size:
                context, shift = self._last.context, len(stamps) - 1 - int(index[0])
        started = self.clock()
        try:
            bodies = generate_window(
                self.generator, stamps, head, window.hands, self.offsets_m, self.rng, context,
                shift, self._frames_needed(stamps),
            )  # fmt: skip
        except (DsposerError, ValueError) as err:
            events.drops.append(f"generation failed: {type(err).__name__}")
            return
        events.generation_s.append(self.clock() - started)
        self._window_serial += 1
        bodies = self._blend(bodies)
        self._last, self._last_stamps = bodies, stamps
        self._answer(bodies, self._unanswered(int(bodies.stamps_ns[-1]) + self._ahead_ns),
                     events, self._first_covered(stamps))  # fmt: skip

    def _frames_needed(self, stamps: np.ndarray) -> int | None:
        """How many of the window's newest frames can still be published or blended from: those
        from the frame at or before the newest head pose answered on (a later head pose's nearest
        frame is there or later; the border frame, that pose's nearest, too); None: all."""
        if self._published_ns is None:
            return None
        i = int(np.searchsorted(stamps, self._published_ns, side="right"))
        return None if i == 0 else len(stamps) - (i - 1)

    def _first_covered(self, stamps: np.ndarray) -> int:
        return int(stamps[0]) - self.period_ns // 2

    def _blend(self, bodies: WindowBodies) -> WindowBodies:
        last = self._last_body
        if self.blend_frames <= 0 or last is None:
            return bodies
        index = np.flatnonzero(bodies.stamps_ns == last.frame_ns)
        if not index.size:
            return bodies
        return blend_border(bodies, int(index[0]), last.rotations, self.offsets_m,
                            self.blend_frames)  # fmt: skip

    def _answer(
        self, bodies: WindowBodies, poses: list[HeadPose], events: BodyEvents, first_covered: int
    ) -> None:
        # first_covered: half a period before the window's first frame (bodies may hold only its
        # newest frames). Nearest frame, the earlier on a tie: frame k covers (mid_{k-1}, mid_k].
        mids = (bodies.stamps_ns[:-1] + bodies.stamps_ns[1:]) // 2
        for pose in poses:
            if pose.stamp_ns in self._late:
                events.skips.append("head pose arrived late in a burst (catching up)")
                self._published_ns = pose.stamp_ns  # passed: later windows do not answer it
                continue
            if pose.stamp_ns < first_covered:
                events.skips.append("head pose no window answered (the imputer reset)")
                continue
            if not self._slots.take(pose.stamp_ns):
                events.skips.append("head pose above max_body_rate_hz")
                self._published_ns = pose.stamp_ns
                continue
            k = int(np.searchsorted(mids, pose.stamp_ns, side="left"))
            relative = bodies.joints_m[k] - bodies.joints_m[k, skeleton.HEAD]
            if self.smoothing is not None:
                relative = self.smoothing(relative, pose.stamp_ns)
            body = Body(
                pose.stamp_ns, pose.position + relative, bodies.rotations[k],
                bodies.position_std_m[k], bodies.num_samples, int(bodies.stamps_ns[k]),
                self._window_serial,
            )  # fmt: skip
            self._measure(body)
            events.bodies.append(body)
            self._published_ns = pose.stamp_ns
            self._last_body = body

    def _measure(self, body: Body) -> None:
        last = self._last_body
        if last is None or not 0 < body.frame_ns - last.frame_ns <= 1.5 * self.period_ns:
            return
        jump = float(np.linalg.norm(body.joints_m - last.joints_m, axis=-1).max())
        (self.border_jumps_m if body.window != last.window else self.inside_jumps_m).append(jump)

    def _now_ns(self) -> int:
        return int(self.clock() * 1e9)

    # -- head poses ------------------------------------------------------------------------

    def _covered(self, stamp_ns: int, bodies: WindowBodies) -> bool:
        new = self._published_ns is None or stamp_ns > self._published_ns
        return new and stamp_ns <= int(bodies.stamps_ns[-1]) + self._ahead_ns

    def _unanswered(self, up_to_ns: int) -> list[HeadPose]:
        lo = (
            0
            if self._published_ns is None
            else bisect.bisect_right(self._stamps, self._published_ns)
        )
        hi = bisect.bisect_right(self._stamps, up_to_ns)
        return self._heads[lo:hi]

    def _pose_at(self, stamp_ns: int) -> HeadPose | None:
        i = bisect.bisect_left(self._stamps, stamp_ns)
        return self._heads[i] if i < len(self._stamps) and self._stamps[i] == stamp_ns else None

    def _frame_before(self, stamp_ns: int) -> HeadPose | None:
        """The imputer's frame before `stamp_ns`, where the previous window shows it: the
        window's predecessor there (overlapping windows), or its newest frame if it ends
        about a period before (windows that just touch); None otherwise (after a reset)."""
        last = self._last_stamps
        if last is None:
            return None
        earlier = last[last < stamp_ns]
        if not earlier.size:
            return None
        if earlier.size == last.size and stamp_ns - earlier[-1] > 1.5 * self.period_ns:
            return None
        return self._pose_at(int(earlier[-1]))

    def _trim(self, events: BodyEvents) -> None:
        n = bisect.bisect_left(self._stamps, self._stamps[-1] - int(self.history_s * 1e9))
        if n == 0:
            return
        answered = 0
        if self._published_ns is not None:
            answered = bisect.bisect_right(self._stamps, self._published_ns, hi=n)
        events.drops += ["head pose no window answered within history_s"] * (n - answered)
        if self._late:
            self._late.difference_update(self._stamps[:n])
        del self._stamps[:n], self._heads[:n]

    def _reset(self, reason: str, events: BodyEvents) -> None:
        lost = len(self._unanswered(self._stamps[-1])) if self._stamps else 0
        events.drops += ["head pose unanswered at a jump back in time"] * lost
        events.drops += ["window pending at a jump back in time"] * len(self._pending)
        events.resets.append(reason)
        self.reset()
