"""Which live windows the imputation node leaves out while it works through a backlog."""

from __future__ import annotations

from dsposer_ros.inference.catch_up import CatchUp

PERIOD = 33_333_333  # a model frame, ns
MS = 1_000_000
CLOCK_OFFSET = 5_000_000_000_000  # steady time and stamps come from different clocks


def run(rule: CatchUp, releases: list[tuple[int, int]]) -> list[bool]:
    """releases: (steady ns, stamp ns) -> left out or not, per release; releases at the same
    steady time come out of one call of the frame assembler, as the node hands them over."""
    nows = [now for now, _ in releases]
    return [
        rule.skip(stamp, now, superseded=i + 1 < len(nows) and nows[i + 1] == now)
        for i, (now, stamp) in enumerate(releases)
    ]


def live(frames: range, lag_ns: int = 20 * MS, start: int = 0) -> list[tuple[int, int]]:
    """Frames released in real time, each `lag_ns` after its stamp."""
    return [(CLOCK_OFFSET + start + k * PERIOD + lag_ns, start + k * PERIOD) for k in frames]


def burst(held: int, after: int, each_ns: int = 8 * MS) -> list[tuple[int, int]]:
    """Live until frame `after`, then `held` frames that were held back released one every
    `each_ns` (the time an inference takes), then live again."""
    releases = live(range(after))
    t = releases[-1][0] + held * PERIOD
    for k in range(after, after + held):
        t += each_ns
        releases.append((t, k * PERIOD))
    k = after + held
    while t - (CLOCK_OFFSET + k * PERIOD) > 20 * MS:  # caught up once the stamps are live again
        t += each_ns
        releases.append((t, k * PERIOD))
        k += 1
    return releases + live(range(k, k + 30))


def test_off_by_default_and_for_ordinary_lag() -> None:
    assert not any(run(CatchUp(), burst(100, 60)))
    jittery = [(now + (k % 7) * 15 * MS, stamp) for k, (now, stamp) in enumerate(live(range(300)))]
    assert not any(run(CatchUp(0.25), jittery))  # detection lag of 20-110 ms


def test_a_burst_leaves_out_windows_but_not_the_last_quarter_second() -> None:
    releases = burst(100, 60)
    skipped = run(CatchUp(0.25, max_skip=10), releases)
    assert not any(skipped[:60])  # before the burst
    backlog = skipped[60:-30]
    assert sum(backlog) >= 0.7 * len(backlog)
    # every 11th window at least, and the frames within 0.25 s of catching up all computed
    runs = "".join("x" if s else "." for s in backlog).split(".")
    assert max(len(r) for r in runs) == 10
    newest_left_out = max(i for i, s in enumerate(skipped) if s)
    now, stamp = releases[newest_left_out]
    assert (now - CLOCK_OFFSET) - stamp > 0.25e9 - 20 * MS
    assert not any(skipped[-30:])  # live again


def test_as_fast_and_slow_replays_and_a_hand_stall_leave_nothing_out() -> None:
    # as fast as possible: the stamps run ahead of steady time, never behind
    fast = [(CLOCK_OFFSET + k * 5 * MS, k * PERIOD) for k in range(600)]
    assert not any(run(CatchUp(0.25), fast))
    # half speed: the frames fall behind, but at less than real speed
    slow = [(CLOCK_OFFSET + 2 * k * PERIOD, k * PERIOD) for k in range(600)]
    assert not any(run(CatchUp(0.25), slow))
    # hand detection stalled: the deadline releases frames 1 s late, a tick's worth at a time
    stall = live(range(60))
    for k in range(60, 300):
        tick = (k - 60) // 8 + 1
        stall.append((CLOCK_OFFSET + 60 * PERIOD + tick * 8 * PERIOD + 1_000 * MS, k * PERIOD))
    skipped = run(CatchUp(0.25), stall)
    assert not any(skipped[:60])
    # within one tick the released frames supersede each other; the newest of each is computed
    ticks = [skipped[60 + 8 * i : 68 + 8 * i] for i in range(30)]
    assert all(tick == [True] * 7 + [False] for tick in ticks)
    assert not any(run(CatchUp(0.0), stall))  # off: every window


def test_stamps_going_back_start_a_new_timeline() -> None:
    rule = CatchUp(0.25)
    run(rule, live(range(100)))
    # a bag loop: the same steady clock, stamps from the start again, released in real time
    again = live(range(60), start=-100 * PERIOD)
    again = [(now + 200 * PERIOD, stamp) for now, stamp in again]
    assert not any(run(rule, again))


def test_a_burst_that_lost_its_oldest_frames_is_still_caught_up() -> None:
    """A reader's queue overflowing in the burst loses its oldest frames: a gap in the stamps
    (the window resets) on the same clock."""
    releases = burst(100, 60)
    lossy = releases[:60] + releases[110:]
    skipped = run(CatchUp(0.25), lossy)
    assert sum(skipped[60:-30]) >= 0.5 * len(skipped[60:-30])
