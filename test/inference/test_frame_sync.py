from __future__ import annotations

import numpy as np

from dsposer_ros.inference.frame_sync import FrameAssembler, SlidingWindow

PERIOD = 33_333_333
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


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


def test_frames_pair_head_and_hands_in_order() -> None:
    frames, drops, resets = feed(FrameAssembler(), 10)
    assert [f.stamp_ns for f in frames] == [i * PERIOD for i in range(10)]
    assert all(f.visible[0] and not f.visible[1] for f in frames)
    assert np.allclose(frames[3].hands[0], hands(3)[0]) and np.isnan(frames[3].hands[1]).all()
    assert not drops and not resets


def test_missing_hands_released_after_latency_as_not_seen() -> None:
    a = FrameAssembler(max_hand_latency_s=0.1)
    frames, _, _ = feed(a, 10, hand_every=0)
    # 0.1 s = 3 frames: the newest ones still wait for hands.
    assert len(frames) == 6
    assert not any(f.visible.any() for f in frames)


def test_hands_arriving_before_the_head_are_kept() -> None:
    a = FrameAssembler()
    assert not a.add_hands(0, np.array([True, True]), hands(0)).drops
    ev = a.add_head(0, np.zeros(3), IDENTITY)
    assert len(ev.frames) == 1 and ev.frames[0].visible.all()


def test_duplicates_out_of_order_and_nan_are_dropped() -> None:
    a = FrameAssembler()
    feed(a, 5)
    assert a.add_head(3 * PERIOD, np.zeros(3), IDENTITY).drops
    assert a.add_head(4 * PERIOD, np.zeros(3), IDENTITY).drops
    assert a.add_head(5 * PERIOD, np.array([np.nan, 0, 0]), IDENTITY).drops
    assert a.add_head(5 * PERIOD, np.zeros(3), np.zeros(4)).drops
    assert a.add_hands(2 * PERIOD, np.array([True, False]), hands(2)).drops
    ev = a.add_head(5 * PERIOD, np.zeros(3), IDENTITY)
    assert not ev.drops
    bad = hands(5)
    bad[0, 0] = np.nan
    assert a.add_hands(5 * PERIOD, np.array([True, False]), bad).drops
    assert not a.add_hands(5 * PERIOD, np.array([True, False]), hands(5)).drops
    assert a.add_hands(5 * PERIOD, np.array([True, False]), hands(5)).drops  # duplicate


def test_time_jump_back_and_gap_reset() -> None:
    a = FrameAssembler()
    feed(a, 20)
    _, _, resets = feed(a, 3, start=0)
    assert resets == ["time jumped backwards (bag loop or clock reset)"]
    _, _, resets = feed(a, 3, start=100)
    assert len(resets) == 1 and "gap" in resets[0]


def test_fast_head_is_decimated_to_the_frame_rate() -> None:
    a = FrameAssembler(frame_rate_hz=30.0, max_hand_latency_s=0.0)
    frames = []
    for i in range(120):  # 1 s at 120 Hz
        frames += a.add_head(i * PERIOD // 4, np.zeros(3), IDENTITY).frames
    assert 29 <= len(frames) <= 31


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


def test_gap_releases_old_frames_before_the_reset() -> None:
    a = FrameAssembler(max_hand_latency_s=10.0)  # frames wait for hands that never come
    for i in range(5):
        a.add_head(i * PERIOD, np.zeros(3), IDENTITY)
    ev = a.add_head(100 * PERIOD, np.zeros(3), IDENTITY)
    kinds = [type(e).__name__ for e in ev.ordered]
    assert kinds == ["Frame"] * 5 + ["Reset"]
    window = SlidingWindow(length=40, stride=1, hand_dimensions=9)
    for frame in ev.frames:
        window.push(frame)  # frames never seen still push (all hands invisible)
    _, _, hand_arr, visible = window.arrays()
    assert not visible.any() and np.isfinite(hand_arr).all()
