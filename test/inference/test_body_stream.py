"""BodyStream: one body per head pose, carried between model frames, continuity, bad input."""

from __future__ import annotations

import numpy as np
from helpers.stand_in_generator import OFFSETS_M, StandInGenerator

from dsposer_ros import skeleton
from dsposer_ros.geometry import axis_angle_to_matrix, matrix_to_rot6d
from dsposer_ros.inference.body_generator import assemble_bodies
from dsposer_ros.inference.body_stream import BodyStream, HeadPose, ImputedWindow
from dsposer_ros.inference.frame_sync import Frame, SlidingWindow
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.signals.tracking import head_signal_from_poses

P = 33_333_333
BASE = 1_700_000_000_000_000_000


def head(i: int, rate_hz: float = 30.0, t0: int = BASE) -> HeadPose:
    t = i / rate_hz
    yaw = 0.3 * np.sin(t)
    quat = np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])
    return HeadPose(t0 + round(i * 1e9 / rate_hz), np.array([0.3 * t, 0.1 * np.sin(t), 1.6]), quat)


def window(stamps: list[int], d: int = 9) -> ImputedWindow:
    t = len(stamps)
    mean = np.zeros((t, 2, d))
    return ImputedWindow(
        np.array(stamps, np.int64),
        ImputedHands(mean, np.full_like(mean, 1e-3), np.full_like(mean, 1e-4),
                     np.zeros((t, 2), bool)),
    )  # fmt: skip


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    parents = np.array(skeleton.PARENTS[1:])
    return np.linalg.norm(joints[..., 1:, :] - joints[..., parents, :], axis=-1)


def run_offline(
    stream: BodyStream, heads: list[HeadPose], frames: list[int], stride: int = 20, length: int = 40
) -> list:
    """Heads in, then an imputer-like window (newest `length` frames) every `stride` frames."""
    bodies, in_window = [], []
    frame_set = set(frames)
    for pose in heads:
        bodies += stream.add_head(pose).bodies
        if pose.stamp_ns in frame_set:
            in_window.append(pose.stamp_ns)
            if len(in_window) % stride == 0:
                bodies += stream.add_window(window(in_window[-length:])).bodies
    return bodies


def test_every_head_pose_at_60_hz_gets_a_body_carried_with_the_head() -> None:
    gen = StandInGenerator()
    stream = BodyStream(gen, OFFSETS_M)
    heads = [head(i, 60.0) for i in range(240)]
    frames = [h.stamp_ns for h in heads[::2]]  # the imputer's 30 fps frames
    bodies = run_offline(stream, heads, frames)
    answered = [b.stamp_ns for b in bodies]
    # every head pose up to the newest window's last frame + half a period, once, in order
    assert answered == [h.stamp_ns for h in heads]
    by_stamp = {h.stamp_ns: h for h in heads}
    for body in bodies:
        assert np.allclose(body.joints_m[skeleton.HEAD], by_stamp[body.stamp_ns].position)
        assert np.allclose(bone_lengths(body.joints_m), np.linalg.norm(OFFSETS_M[1:], axis=-1))
        assert abs(body.stamp_ns - body.frame_ns) <= P // 2 + 1  # ns rounding of 60 Hz
    # context and shift passed on: windows of 20, then 40 moved by 20 frames
    assert gen.calls[0][0] is None and gen.calls[1] == (1, 20, (1, 40, 18))


def test_a_head_stream_faster_than_max_body_rate_hz_gets_one_body_per_slot() -> None:
    """250 Hz head poses, at most 150 bodies a second: one body in every 1/150 s slot of the
    stamps, the rest skipped and counted; a 90 Hz stream under the same cap loses none."""
    for rate_hz, cap in ((250.0, 150.0), (90.0, 150.0)):
        stream = BodyStream(StandInGenerator(), OFFSETS_M, max_body_rate_hz=cap)
        heads = [head(i, rate_hz) for i in range(int(rate_hz * 4))]
        step = rate_hz / 30.0
        frames = [heads[round(k * step)].stamp_ns for k in range(int(len(heads) / step))]
        bodies, skips = [], []
        frame_set, in_window = set(frames), []
        for pose in heads:
            ev = stream.add_head(pose)
            bodies, skips = bodies + ev.bodies, skips + ev.skips
            if pose.stamp_ns in frame_set:
                in_window.append(pose.stamp_ns)
                if len(in_window) % 20 == 0:
                    ev = stream.add_window(window(in_window[-40:]))
                    bodies, skips = bodies + ev.bodies, skips + ev.skips
        answered = [b.stamp_ns for b in bodies]
        slot = 1e9 / cap
        slots = [a // slot for a in answered]
        assert len(set(slots)) == len(slots)  # never two bodies in one slot
        skipped = skips.count("head pose above max_body_rate_hz")
        if rate_hz < cap:
            assert skipped == 0 and answered == [h.stamp_ns for h in heads][: len(answered)]
        else:
            # every slot that held a head pose up to the last body has one, the rest skipped
            held = {h.stamp_ns // slot for h in heads if h.stamp_ns <= answered[-1]}
            assert set(slots) == held and skipped == sum(
                1 for h in heads if h.stamp_ns <= answered[-1]) - len(answered)  # fmt: skip
            assert 0.55 < len(answered) / sum(h.stamp_ns <= answered[-1] for h in heads) < 0.65


def test_head_features_are_the_imputers() -> None:
    captured = []

    class Capture(StandInGenerator):
        def generate(self, head, *args, **kwargs):  # type: ignore[override]
            captured.append(head[0].copy())
            return super().generate(head, *args, **kwargs)

    stream = BodyStream(Capture(), OFFSETS_M)
    heads = [head(i) for i in range(80)]
    sliding = SlidingWindow(40, 20, 9, 10)
    expected = []
    for pose in heads:
        stream.add_head(pose)
        sliding.push(Frame(pose.stamp_ns, pose.position, pose.quat_xyzw, np.zeros((2, 9)),
                           np.zeros(2, bool)))  # fmt: skip
        if sliding.due():
            stamps, h, *_ = sliding.arrays()
            expected.append(h)
            stream.add_window(window(list(stamps)))
    assert len(captured) == 4
    assert np.allclose(captured[0][-20:], expected[0], atol=1e-6)  # padded at the front
    for got, want in zip(captured[1:], expected[1:], strict=True):
        assert np.allclose(got, want, atol=1e-6)
    all_rows = head_signal_from_poses(np.stack([p.position for p in heads]),
                                      np.stack([p.quat_xyzw for p in heads]))  # fmt: skip
    assert np.allclose(captured[-1], all_rows[40:80], atol=1e-6)


def test_blending_removes_the_border_jump() -> None:
    jumps = {}
    for frames in (0, 5):
        stream = BodyStream(StandInGenerator(bend_per_window_rad=0.5), OFFSETS_M,
                            blend_frames=frames)  # fmt: skip
        heads = [head(i) for i in range(200)]
        bodies = run_offline(stream, heads, [h.stamp_ns for h in heads])
        assert len(bodies) == 200
        for body in bodies:
            assert np.allclose(bone_lengths(body.joints_m), np.linalg.norm(OFFSETS_M[1:], axis=-1))
        jumps[frames] = (max(stream.border_jumps_m), max(stream.inside_jumps_m))
    assert jumps[0][0] > 0.04  # 0.5 rad of elbow on a 10 cm forearm
    assert jumps[5][0] < jumps[0][0] / 3


def test_windows_before_their_head_poses_wait_for_them() -> None:
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    heads = [head(i) for i in range(20)]
    assert stream.add_window(window([h.stamp_ns for h in heads])).bodies == []
    bodies = [b for h in heads for b in stream.add_head(h).bodies]
    assert [b.stamp_ns for b in bodies] == [h.stamp_ns for h in heads]


def test_live_windows_superseded_while_waiting_lose_no_body() -> None:
    """A burst of live windows (one per frame) ahead of their head poses: the oldest beyond
    max_pending_windows are superseded, not lost, since the next covers their frames; a window
    with frames no later one covers is a drop."""
    stream = BodyStream(StandInGenerator(), OFFSETS_M, max_pending_windows=4)
    heads = [head(i) for i in range(80)]
    stamps = [h.stamp_ns for h in heads]

    def live_window(i: int) -> ImputedWindow:
        return window(stamps[max(0, i - 39):i + 1])

    for i in range(40):  # in step: a head pose, then its frame's window
        stream.add_head(heads[i])
        stream.add_window(live_window(i))
    skips, drops, bodies = [], [], []
    for i in range(40, 80):  # then the windows of frames 40..79 before their head poses
        ev = stream.add_window(live_window(i))
        skips, drops = skips + ev.skips, drops + ev.drops
    assert drops == [] and skips == ["window superseded while waiting for its head poses"] * 36
    for h in heads[40:]:
        bodies += stream.add_head(h).bodies
    assert [b.stamp_ns for b in bodies] == stamps[40:]  # every later pose answered, in order
    far = BodyStream(StandInGenerator(), OFFSETS_M, max_pending_windows=1)
    far.add_head(heads[0])
    far.add_window(window(stamps[1:11]))
    ev = far.add_window(window(stamps[20:30]))  # frames 1..19 covered by no later window
    assert ev.drops == ["burst: windows waiting for their head poses"] and ev.skips == []


def test_a_window_with_head_poses_missing_uses_its_newest_frames_after_them() -> None:
    # a restarted body generator: its head poses begin 30 frames into the imputer's window
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    heads = [head(i) for i in range(40)]
    for h in heads[30:]:
        stream.add_head(h)
    events = stream.add_window(window([h.stamp_ns for h in heads]))
    assert not events.drops
    assert [b.stamp_ns for b in events.bodies] == [h.stamp_ns for h in heads[30:]]
    # fewer than min_frames held, or a hole inside what is held: dropped as before
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    for h in heads[35:]:
        stream.add_head(h)
    assert stream.add_window(window([h.stamp_ns for h in heads])).drops == [
        "window without its head poses"
    ]
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    for h in heads[20:30] + heads[31:39] + [head(40)]:
        stream.add_head(h)
    assert stream.add_window(window([h.stamp_ns for h in heads])).drops == [
        "window without its head poses"
    ]  # the newest frame's own head pose lost, too few before it
    # lost inside the window (the reader overflowed while the node was busy): interpolated,
    # the window generated whole; the lost ones themselves get no body (never held)
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    for h in heads[:20] + heads[25:]:
        stream.add_head(h)
    events = stream.add_window(window([h.stamp_ns for h in heads]))
    assert not events.drops
    assert [b.stamp_ns for b in events.bodies] == [h.stamp_ns for h in heads[:20] + heads[25:]]
    # at the start of it, with enough frames after (a restart, a burst's oldest lost): those
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    for h in heads[25:]:
        stream.add_head(h)
    events = stream.add_window(window([h.stamp_ns for h in heads]))
    assert not events.drops
    assert [b.stamp_ns for b in events.bodies] == [h.stamp_ns for h in heads[25:]]


def test_bad_windows_and_time_jumps_are_dropped_and_survived() -> None:
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    heads = [head(i) for i in range(40)]
    for h in heads:
        stream.add_head(h)
    stamps = [h.stamp_ns for h in heads[:20]]
    bad = window(stamps)
    bad.hands.mean[3, 0, 0] = np.nan
    assert stream.add_window(bad).drops == ["window not finite"]
    assert stream.add_window(window(stamps[::-1])).drops == [
        "malformed window (stamps not increasing)"
    ]
    missing = window([s + 1000 for s in stamps])
    assert stream.add_window(missing).drops == ["window without its head poses"]
    assert len(stream.add_window(window(stamps)).bodies) == 20
    assert stream.add_window(window(stamps)).drops == ["window out of order or duplicate"]
    assert stream.add_head(heads[39]).drops == ["head pose out of order or duplicate"]
    # a bag loop: the unanswered heads are dropped, then the new timeline is served
    events = stream.add_head(head(0, t0=BASE - 10**10))
    assert events.resets and events.drops.count("head pose unanswered at a jump back in time") == 20
    loop = [head(i, t0=BASE - 10**10) for i in range(1, 20)]
    for h in loop:
        stream.add_head(h)
    out = stream.add_window(
        window([head(0, t0=BASE - 10**10).stamp_ns] + [h.stamp_ns for h in loop])
    )
    assert len(out.bodies) == 20


def test_head_poses_no_window_covers_are_dropped() -> None:
    stream = BodyStream(StandInGenerator(), OFFSETS_M)
    heads = [head(i) for i in range(50)]
    for h in heads:
        stream.add_head(h)
    events = stream.add_window(window([h.stamp_ns for h in heads[30:50]]))
    assert len(events.bodies) == 20
    assert events.skips == ["head pose no window answered (the imputer reset)"] * 30
    assert not events.drops


def test_carrying_ahead_answers_head_poses_between_frames_at_once() -> None:
    """Live: a 60 Hz head pose just after the newest model frame gets that frame's body (carried
    with the head) when it arrives, instead of waiting for the next frame's window."""
    outcomes = {}
    for carry in (0.5, 0.75):
        stream = BodyStream(StandInGenerator(), OFFSETS_M, carry_ahead=carry)
        heads = [head(i) for i in range(40)]
        for h in heads:
            stream.add_head(h)
        stream.add_window(window([h.stamp_ns for h in heads]))
        mid = HeadPose(heads[39].stamp_ns + 16_666_667, heads[39].position, heads[39].quat_xyzw)
        outcomes[carry] = stream.add_head(mid).bodies
    assert outcomes[0.5] == []  # nearer the next frame: waits for its window
    (body,) = outcomes[0.75]
    assert body.stamp_ns == heads[39].stamp_ns + 16_666_667
    assert body.frame_ns == heads[39].stamp_ns  # the newest frame's body, carried


def test_smoothing_takes_out_flicker_and_keeps_the_head_on_the_headset() -> None:
    from dsposer_ros.signals.one_euro import OneEuroFilter

    class Flicker(StandInGenerator):
        """Each window bends the elbow the other way: a sample-to-sample flicker."""

        def generate(self, *args, **kwargs):  # type: ignore[override]
            n = len(self.calls) + 1  # the stand-in bends by bend * n: make that +-0.2 rad
            self.bend = 0.2 * (-1) ** n / n
            return super().generate(*args, **kwargs)

    wrist = skeleton.JOINT_INDEX["left_wrist"]
    flicker = {}
    for smoothing in (None, OneEuroFilter(min_cutoff_hz=1.0, beta=2.0)):
        stream = BodyStream(Flicker(), OFFSETS_M, smoothing=smoothing)
        heads = [head(i) for i in range(120)]
        bodies = run_offline(stream, heads, [h.stamp_ns for h in heads], stride=1)
        assert [b.stamp_ns for b in bodies] == [h.stamp_ns for h in heads]
        for body, pose in zip(bodies, heads, strict=True):
            assert np.allclose(body.joints_m[skeleton.HEAD], pose.position)
        rel = np.stack([b.joints_m[wrist] - b.joints_m[skeleton.HEAD] for b in bodies[40:]])
        flicker[smoothing is None] = float(np.linalg.norm(np.diff(rel, axis=0), axis=-1).mean())
    assert flicker[False] < 0.3 * flicker[True]


class PerFrame(StandInGenerator):
    """A body that differs on every frame (the elbow follows the head's x), so a stream that
    took the wrong frame of a window would show it."""

    def __init__(self) -> None:
        super().__init__()
        self.newest: list[int | None] = []

    def generate(self, head, imputed, offsets_m, rng=None, context=None, shift=0, newest=None):  # type: ignore[override]
        self.newest.append(newest)
        self.calls.append((context, shift, head.shape))
        b, t = head.shape[:2]
        local = np.broadcast_to(np.eye(3), (b, t, skeleton.NUM_JOINTS, 3, 3)).copy()
        axis = np.zeros((b, t, 3))
        axis[..., 1] = np.asarray(head[..., 0], np.float64) + 0.1 * len(self.calls)
        local[..., skeleton.JOINT_INDEX["left_elbow"], :, :] = axis_angle_to_matrix(axis)
        body = matrix_to_rot6d(local).reshape(b, t, -1)
        return assemble_bodies(body[None], offsets_m, head, len(self.calls), newest)


class DecodingEveryFrame(BodyStream):
    def _frames_needed(self, stamps: np.ndarray) -> None:
        return None


def test_decoding_only_the_newest_frames_publishes_the_same_bodies() -> None:
    """The stream asks for the frames it can still publish or blend from (live: two of forty);
    what it publishes is what decoding every frame gives, at 30 and 60 Hz, strides 1 and 20,
    with blending, carrying ahead and an imputer reset in the middle."""
    for rate, stride, blend, carry in ((30, 1, 0, 0.5), (60, 1, 3, 0.75), (60, 20, 5, 0.5)):
        out, asked = {}, {}
        for kind in (DecodingEveryFrame, BodyStream):
            gen = PerFrame()
            stream = kind(gen, OFFSETS_M, blend_frames=blend, carry_ahead=carry)
            heads = [head(i, rate) for i in range(6 * rate)]
            frames = [h.stamp_ns for h in heads[:: rate // 30]]
            gap = set(frames[70:110])  # the imputer resets: no frames for 40 frames
            bodies = run_offline(stream, heads, [f for f in frames if f not in gap], stride)
            out[kind] = [(b.stamp_ns, b.frame_ns, b.joints_m, b.rotations) for b in bodies]
            asked[kind] = gen.newest
        assert len(out[BodyStream]) == len(out[DecodingEveryFrame]) > 100
        for a, b in zip(out[DecodingEveryFrame], out[BodyStream], strict=True):
            assert a[:2] == b[:2]
            assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
        newest = [n for n in asked[BodyStream] if n is not None]
        assert max(newest) == (2 if stride == 1 else 21)  # the border frame and what is new


def test_without_chained_context_every_window_is_generated_afresh() -> None:
    """chain_context False: no window gets the previous one's codes; every head pose still gets
    its body, from the same frames."""
    heads = [head(i) for i in range(120)]
    frames = [h.stamp_ns for h in heads]
    out = {}
    for chained in (True, False):
        gen = StandInGenerator()
        stream = BodyStream(gen, OFFSETS_M, carry_ahead=0.75, chain_context=chained)
        bodies = run_offline(stream, heads, frames, stride=1)
        out[chained] = [(b.stamp_ns, b.frame_ns) for b in bodies]
        shifts = [shift for _, shift, _ in gen.calls[1:]]
        contexts = [context for context, _, _ in gen.calls[1:]]
        if chained:
            assert set(shifts) == {1} and all(c is not None for c in contexts)
        else:
            assert set(shifts) == {0} and all(c is None for c in contexts)
    assert out[True] == out[False] and len(out[True]) == 120
