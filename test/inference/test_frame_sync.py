from __future__ import annotations

import itertools

import numpy as np

from dsposer_ros.inference.frame_sync import FrameAssembler, SlidingWindow, StreamEvents

PERIOD = 33_333_333
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


class FakeClock:
    """Steady time that moves only when the test says so."""

    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def hands(x: float) -> np.ndarray:
    return np.array([[x, 0.2, 1.0], [x, -0.2, 1.0]])


def feed(assembler: FrameAssembler, n: int, start: int = 0, hand_every: int = 1):
    frames, drops, resets = [], [], []
    for i in range(start, start + n):
        stamp = i * PERIOD
        for ev in (
            assembler.add_head(stamp, np.array([0.01 * i, 0, 1.6]), IDENTITY),
            assembler.add_hands(stamp, np.array([i % hand_every == 0, False]), hands(i))
            if hand_every
            else None,
        ):
            if ev is not None:
                frames += ev.frames
                drops += ev.drops
                resets += ev.resets
    return frames, drops, resets


def collect(events: list[StreamEvents]) -> tuple[list, list[str]]:
    """Frames as comparable tuples (resets as strings), and the drops."""
    out, drops = [], []
    for ev in events:
        drops += ev.drops
        for e in ev.ordered:
            if hasattr(e, "stamp_ns"):
                out.append((e.stamp_ns, tuple(e.visible), np.nan_to_num(e.hands[:, :1]).tobytes()))
            else:
                out.append(e.reason)
    return out, drops


def test_frames_pair_head_and_hands_in_order() -> None:
    frames, drops, resets = feed(FrameAssembler(), 10)
    assert [f.stamp_ns for f in frames] == [i * PERIOD for i in range(10)]
    assert all(f.visible[0] and not f.visible[1] for f in frames)
    assert np.allclose(frames[3].hands[0], hands(3)[0]) and np.isnan(frames[3].hands[1]).all()
    assert not drops and not resets


def test_pairing_does_not_depend_on_arrival_order() -> None:
    """Heads and hands are separate topics: whichever comes first, and however far ahead, the
    frames and their hands are the same (a bag played as fast as possible as at 1x)."""
    heads = [("head", i * PERIOD + (i % 3) * 1_000_000) for i in range(60)]
    hand = [("hands", i * PERIOD) for i in range(60) if i not in (17, 18)]  # detection skipped 2
    heads += [("head", 3_000_000_000 + i * PERIOD) for i in range(30)]  # a gap: the window resets
    hand += [("hands", 3_000_000_000 + i * PERIOD) for i in range(30)]
    rng = np.random.default_rng(0)

    def run(order: list[tuple[str, int]]) -> tuple[list, list[str]]:
        a = FrameAssembler(clock=FakeClock())  # steady time stands still: no deadline release
        events = []
        for kind, stamp in order:
            if kind == "head":
                events.append(a.add_head(stamp, np.array([stamp * 1e-9, 0, 1.6]), IDENTITY))
            else:
                i = stamp // PERIOD
                events.append(a.add_hands(stamp, np.array([i % 4 == 0, i % 5 == 0]), hands(i)))
        return collect(events)

    interleaved = [e for pair in itertools.zip_longest(heads, hand) for e in pair if e]
    reference, drops = run(interleaved)
    assert sum(isinstance(e, tuple) for e in reference) == 90
    assert [e for e in reference if isinstance(e, str)] == ["gap of 1.03 s in the head stream"]
    assert not drops
    orders = [heads + hand, hand + heads, list(reversed(interleaved[::-1]))]
    for _ in range(5):  # random interleavings; each stream keeps its own order
        kinds = rng.permutation(["head"] * len(heads) + ["hands"] * len(hand))
        h, g = iter(heads), iter(hand)
        orders.append([next(h) if k == "head" else next(g) for k in kinds])
    for order in orders:
        assert run(order)[0] == reference
    # Frames whose detection never came are not seen; their neighbours are.
    frames = [e for e in reference if isinstance(e, tuple)]
    assert frames[16][1] == (True, False) and frames[17][1] == (False, False)


def test_frames_wait_for_hands_while_the_hand_stream_is_alive() -> None:
    clock = FakeClock()
    a = FrameAssembler(max_hand_latency_s=0.2, clock=clock)
    for i in range(30):  # heads one second ahead of slow hands
        assert not a.add_head(i * PERIOD, np.zeros(3), IDENTITY).frames
    frames = []
    for i in range(30):
        clock.now_ns += 100_000_000  # 0.1 s per hand: slow, but the stream is alive
        frames += a.add_hands(i * PERIOD, np.array([True, True]), hands(i)).frames
        frames += a.expire().frames
    assert len(frames) == 30 and all(f.visible.all() for f in frames)


def test_missing_hands_released_after_latency_as_not_seen() -> None:
    clock = FakeClock()
    a = FrameAssembler(max_hand_latency_s=0.1, clock=clock)
    frames, _, _ = feed(a, 10, hand_every=0)
    assert not frames  # they wait for hands, however far the head has moved on
    clock.now_ns += 50_000_000
    assert not a.expire().frames
    clock.now_ns += 60_000_000  # the hand stream has been silent for the latency
    frames = a.expire().frames
    assert len(frames) == 10 and not any(f.visible.any() for f in frames)
    # Hands for released frames are too late; newer frames still take theirs.
    assert a.add_hands(5 * PERIOD, np.array([True, True]), hands(5)).drops
    ev = a.add_head(10 * PERIOD, np.zeros(3), IDENTITY)
    ev2 = a.add_hands(10 * PERIOD, np.array([True, True]), hands(10))
    assert not ev.frames and len(ev2.frames) == 1 and ev2.frames[0].visible.all()


def test_hands_arriving_before_the_head_are_kept() -> None:
    a = FrameAssembler()
    assert not a.add_hands(0, np.array([True, True]), hands(0)).drops
    ev = a.add_head(0, np.zeros(3), IDENTITY)
    assert len(ev.frames) == 1 and ev.frames[0].visible.all()


def test_nearest_hand_observation_wins() -> None:
    a = FrameAssembler(clock=FakeClock())
    a.add_head(0, np.zeros(3), IDENTITY)  # frame 0, then a frame at ~P waits for its hands
    a.add_hands(0, np.array([True, True]), hands(0))
    a.add_head(PERIOD, np.zeros(3), IDENTITY)
    a.add_hands(PERIOD - 10_000_000, np.array([True, False]), hands(1))
    assert not a.add_hands(PERIOD - 4_000_000, np.array([False, True]), hands(2)).frames
    ev = a.add_hands(PERIOD + 6_000_000, np.array([True, True]), hands(3))  # farther: loses
    assert [tuple(f.visible) for f in ev.frames] == [(False, True)]


def test_duplicates_out_of_order_and_nan_are_dropped() -> None:
    a = FrameAssembler()
    feed(a, 5)
    assert a.add_head(3 * PERIOD, np.zeros(3), IDENTITY).drops
    assert a.add_head(4 * PERIOD, np.zeros(3), IDENTITY).drops
    assert a.add_head(5 * PERIOD, np.array([np.nan, 0, 0]), IDENTITY).drops
    assert a.add_head(5 * PERIOD, np.zeros(3), np.zeros(4)).drops
    assert a.add_hands(4 * PERIOD, np.array([True, False]), hands(4)).drops  # duplicate
    assert a.add_hands(4 * PERIOD - 5_000_000, np.array([True, False]), hands(4)).drops
    ev = a.add_head(5 * PERIOD, np.zeros(3), IDENTITY)
    assert not ev.drops
    bad = hands(5)
    bad[0, 0] = np.nan
    assert a.add_hands(5 * PERIOD, np.array([True, False]), bad).drops
    assert not a.add_hands(5 * PERIOD, np.array([True, False]), hands(5)).drops
    assert a.add_hands(5 * PERIOD, np.array([True, False]), hands(5)).drops  # duplicate


def test_hands_near_no_frame_are_reported() -> None:
    a = FrameAssembler()
    feed(a, 3)
    a.add_hands(3 * PERIOD, np.array([True, False]), hands(3))
    a.add_hands(4 * PERIOD, np.array([True, False]), hands(4))  # no head pose at 3 or 4
    ev = a.add_head(6 * PERIOD, np.zeros(3), IDENTITY)
    assert ev.drops.count("hand observation matches no head frame") == 2


def test_hands_between_the_frames_of_a_fast_head_still_pair() -> None:
    # 60 Hz head, 30 Hz hands on the even head stamps; the grid starts on an odd one (as after a
    # reset it may): every hand is half a frame period from two frames and must pair with one
    a = FrameAssembler(clock=FakeClock())
    head_period = round(1e9 / 60)
    frames, drops = [], []
    for k in range(1, 200):
        events = [a.add_head(k * head_period, np.zeros(3), IDENTITY)]
        if k % 2 == 0:
            events.append(a.add_hands(k * head_period, np.array([True, False]), hands(k)))
        for ev in events:
            frames += ev.frames
            drops += ev.drops
    assert len(frames) > 90 and not drops
    assert all(f.visible[0] for f in frames[1:])
    # each frame has the earlier of its two equidistant hands: none is used twice
    assert all(f.hand_stamp_ns == f.stamp_ns - head_period for f in frames[1:])


def test_time_jump_back_and_gap_reset() -> None:
    a = FrameAssembler()
    feed(a, 20)
    _, _, resets = feed(a, 3, start=0)
    assert resets == ["time jumped backwards (bag loop or clock reset)"]
    _, _, resets = feed(a, 3, start=100)
    assert len(resets) == 1 and "gap" in resets[0]


def test_fast_head_is_decimated_to_the_frame_rate() -> None:
    a = FrameAssembler(frame_rate_hz=30.0)
    frames = []
    for i in range(121):  # 1 s at 120 Hz, hands only at the model's frames
        stamp = i * PERIOD // 4
        frames += a.add_head(stamp, np.zeros(3), IDENTITY).frames
        frames += a.add_hands(stamp, np.array([True, True]), hands(i)).frames
    assert [f.stamp_ns for f in frames] == [k * PERIOD for k in range(31)]
    assert all(f.visible.all() for f in frames)


def test_burst_is_bounded() -> None:
    a = FrameAssembler(max_pending=8, max_hand_latency_s=100.0)
    drops = []
    for i in range(20):
        drops += a.add_head(i * PERIOD, np.zeros(3), IDENTITY).drops
    assert len(drops) == 12


def test_sliding_window_stride_and_length() -> None:
    a = FrameAssembler()
    frames, _, _ = feed(a, 50)
    window = SlidingWindow(length=40, stride=20, hand_dimensions=3, min_frames=10)
    due_at = []
    for i, frame in enumerate(frames):
        window.push(frame)
        if window.due():
            stamps, head, hand_arr, visible = window.arrays()
            due_at.append((i, len(stamps)))
    assert due_at == [(19, 20), (39, 40)]
    assert head.shape == (40, 18) and hand_arr.shape == (40, 2, 3) and visible.shape == (40, 2)
    assert not np.isnan(hand_arr).any()
    # Velocity of the head features is per frame.
    assert np.allclose(head[1:, 15], 0.01)


def test_frames_before_a_gap_wait_for_their_hands_then_the_reset() -> None:
    a = FrameAssembler(clock=FakeClock())
    for i in range(5):
        a.add_head(i * PERIOD, np.zeros(3), IDENTITY)
    ev = a.add_head(100 * PERIOD, np.zeros(3), IDENTITY)  # the head is past a gap already
    assert not ev.ordered
    ordered = []
    for i in [*range(5), 100]:  # their hands come late
        ordered += a.add_hands(i * PERIOD, np.array([i == 2, False]), hands(i)).ordered
    kinds = [type(e).__name__ for e in ordered]
    assert kinds == ["Frame"] * 5 + ["Reset", "Frame"]
    assert [bool(f.visible[0]) for f in ordered[:5]] == [False, False, True, False, False]
    window = SlidingWindow(length=40, stride=1, hand_dimensions=9)
    for frame in ordered[:5]:
        window.push(frame)  # frames never seen still push (all hands invisible)
    _, _, hand_arr, visible = window.arrays()
    assert visible.sum() == 1 and np.isfinite(hand_arr).all()


def run_events(order: list[tuple[str, int]]) -> list:
    """Feed ("head" | "hands", stamp) events; -> frames as (stamp, visible) and reset reasons."""
    a = FrameAssembler(clock=FakeClock())
    out = []
    for kind, stamp in order:
        if kind == "head":
            ev = a.add_head(stamp, np.zeros(3), IDENTITY)
        else:
            i = stamp // PERIOD
            ev = a.add_hands(stamp, np.array([i % 3 == 0, True]), hands(i))
        out += [(e.stamp_ns, tuple(e.visible)) if hasattr(e, "stamp_ns") else e.reason
                for e in ev.ordered]  # fmt: skip
    return out


def test_a_bag_loop_reaches_heads_and_hands_in_either_order() -> None:
    heads = [("head", i * PERIOD) for i in range(40)]
    hand = [("hands", i * PERIOD) for i in range(40)]
    one_pass = [e for pair in zip(heads, hand, strict=True) for e in pair]
    reference = run_events(one_pass + one_pass)
    jump = reference.index("time jumped backwards (bag loop or clock reset)")
    assert jump == 40 and len(reference) == 81
    assert all(v == (i % 3 == 0, True) for i, (_, v) in enumerate(reference[:jump]))
    # The second pass's hands arrive before its heads: same result.
    assert run_events(one_pass + hand + heads) == reference
    # The second pass's heads arrive before the first pass's last hands: those frames go out
    # with what they have, the second pass is as before.
    late = one_pass[:60] + heads + [e for e in one_pass[60:] if e[0] == "hands"] + hand
    got = run_events(late)
    assert got[got.index(reference[jump]) :] == reference[jump:]


def test_stray_old_messages_do_not_stall_the_streams() -> None:
    order = []
    for i in range(200):
        order += [("head", i * PERIOD), ("hands", i * PERIOD)]
        if i == 30:
            order.append(("hands", 7 * PERIOD))  # an old hand observation again
        if i == 60:
            order.append(("head", 5 * PERIOD))  # an old head pose again
    frames = [e for e in run_events(order) if isinstance(e, tuple)]
    seen = {stamp // PERIOD for stamp, v in frames if v[1]}
    # The stray hand costs nothing; after the stray head the hands are dropped as of the old
    # timeline until they have gone on max_loop_skew_s (2 s = 60 frames).
    assert set(range(60)) <= seen and set(range(122, 199)) <= seen
    assert not seen & set(range(62, 119))


def test_a_frame_just_after_its_hand_goes_out_with_that_hand_without_waiting() -> None:
    """A 60 Hz head resampled from a 30 Hz recording sits a few hundred ns after the hands: the
    frame is released when its hand arrives, not a hand period later (issue 11's 60 Hz latency)."""
    a = FrameAssembler(clock=FakeClock())
    released_after: dict[int, int] = {}
    for i in range(40):
        hand_ns = i * PERIOD
        for j in (0, 1):  # two head poses per hand period, the first 400 ns after the hand
            ev = a.add_head(hand_ns + 400 + j * (PERIOD // 2), np.array([0.01 * i, 0, 1.6]),
                            IDENTITY)  # fmt: skip
            released_after.update({f.stamp_ns: i for f in ev.frames})
        ev = a.add_hands(hand_ns, np.array([True, False]), hands(i))
        for f in ev.frames:
            released_after[f.stamp_ns] = i
            assert f.visible[0] and f.hands[0, 0] == hands(f.stamp_ns // PERIOD)[0, 0]
    frames = sorted(released_after)
    assert len(frames) >= 38
    # with its own hand, once two hands have shown the stream's spacing
    assert all(released_after[s] == s // PERIOD for s in frames[1:])
    assert released_after[frames[0]] == 1
