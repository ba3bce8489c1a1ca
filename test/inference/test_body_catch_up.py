"""The body generator catching up after a burst (live): head poses that arrived late get no body;
ordinary streams, replays at any speed and sustained lag lose nothing."""

from __future__ import annotations

from helpers.stand_in_generator import OFFSETS_M, StandInGenerator

from dsposer_ros.inference.body_stream import BodyStream
from inference.test_body_stream import head, window

MS = 1_000_000
HZ = 60.0
CLOCK_OFFSET = 7_000_000_000_000  # steady time and stamps come from different clocks
LAG_S = 0.25


class Clock:
    now_ns = 0

    def __call__(self) -> float:
        return self.now_ns / 1e9


def timeline(
    n: int, pace: float = 1.0, window_delay_ns: int = 40 * MS,
    stall: tuple[int, int] | None = None, catch_up_s: float = 0.3,
) -> list[tuple[int, str, int]]:
    """(steady ns, "head" | "window", head index) of a 60 Hz head stream whose stamps advance
    `pace` times as fast as steady time, a stride-1 window at every other head pose (the 30 fps
    frames) `window_delay_ns` later. `stall` = (first, last) head index held back and sent at
    once after `last`; the imputer then works through the held-back frames' windows, the newest
    of them stale, in `catch_up_s` (its own catch-up leaves most out: here one every 10 frames)."""
    events = []
    stamp = [head(i, HZ).stamp_ns - head(0, HZ).stamp_ns for i in range(n)]
    arrive = [CLOCK_OFFSET + int(s / pace) for s in stamp]
    held = range(stall[0], stall[1] + 1) if stall else range(0)
    flush = arrive[stall[1]] if stall else 0
    for i in range(n):
        events.append((flush if i in held else arrive[i], "head", i))
        if i % 2:
            continue
        if i in held:
            if (i - held.start) % 20 == 0:  # the imputer's stale windows, one by one
                done = flush + int(catch_up_s * 1e9 * (i - held.start) / len(held))
                events.append((done + window_delay_ns, "window", i))
        else:
            after = stall is not None and i > stall[1]  # the imputer still busy with the backlog
            at = max(arrive[i], flush + int(catch_up_s * 1e9)) if after else arrive[i]
            events.append((at + window_delay_ns, "window", i))
    return sorted(events, key=lambda e: (e[0], e[1] == "window"))


def run(
    events: list[tuple[int, str, int]], lag_s: float, busy_ns: tuple[int, int] | None = None,
    tell_received: bool = True,
) -> tuple[list[int], list[str]]:
    """-> the head indices answered with a body, in order, and the skip reasons. `busy_ns`:
    steady times (from the stream's start) in which the node takes nothing; what came meanwhile
    is taken at its end, told when it was received unless not `tell_received`."""
    clock = Clock()
    stream = BodyStream(StandInGenerator(), OFFSETS_M, clock=clock, carry_ahead=0.75,
                        catch_up_lag_s=lag_s, chain_context=False)  # fmt: skip
    heads = [head(i, HZ) for i in range(max(i for _, _, i in events) + 1)]
    index = {h.stamp_ns: i for i, h in enumerate(heads)}
    answered, skips = [], []
    for received, kind, i in events:
        now = received
        if busy_ns and CLOCK_OFFSET + busy_ns[0] <= received < CLOCK_OFFSET + busy_ns[1]:
            now = CLOCK_OFFSET + busy_ns[1] + i * 10_000  # taken one after the other
        clock.now_ns = now
        if kind == "head":
            got = stream.add_head(heads[i], received if tell_received else 0)
        else:
            got = stream.add_window(window([h.stamp_ns for h in heads[max(0, i - 78) : i + 1 : 2]]))
        assert not got.drops, (now, kind, i, got.drops)
        answered += [index[b.stamp_ns] for b in got.bodies]
        skips += got.skips
    return answered, skips


def test_head_poses_that_came_late_in_a_burst_get_no_body_those_on_time_all_do() -> None:
    events = timeline(1200, stall=(700, 900))
    answered, skips = run(events, 0.0)
    assert answered == list(range(1200)) and not skips  # off: every head pose, late ones too

    answered, skips = run(events, LAG_S)
    left_out = sorted(set(range(1200)) - set(answered))
    assert answered == sorted(answered)  # in order
    # the held-back poses that arrived over lag_s later than usual get no body, counted; the
    # last quarter second of them, and every pose that came on time, do, however late their
    # windows (the imputer is busy 0.3 s after the flush)
    on_time = round(900 - LAG_S * HZ)  # of the flushed poses, those within lag_s of the last
    assert len(left_out) > 150 and min(left_out) > 700 and max(left_out) < on_time
    assert set(range(on_time, 1200)) <= set(answered)
    assert skips.count("head pose arrived late in a burst (catching up)") == len(left_out)
    assert skips.count("window ending at a late head pose (catching up)") >= 5


def test_ordinary_lag_fast_replays_and_sustained_lag_lose_no_body() -> None:
    for events in (
        timeline(900, window_delay_ns=120 * MS),  # a slow imputer, steadily
        timeline(900, pace=10.0, window_delay_ns=40 * MS),  # a bag played as fast as possible
        timeline(900, pace=10.0, stall=(400, 600)),  # ... with a hiccup of the player
        timeline(900, pace=0.5),  # played slowly
        timeline(900, window_delay_ns=600 * MS),  # overloaded from the start: the baseline
    ):
        answered, skips = run(events, LAG_S)
        assert answered == list(range(900)), skips[:3]
        assert not skips


def test_a_stream_that_begins_with_a_backlog_is_answered_in_full() -> None:
    # its first 3.3 s at once (a recording flushed on connection): not known to be live
    answered, skips = run(timeline(400, stall=(0, 200)), LAG_S)
    assert answered == list(range(400)) and not skips


def test_a_node_that_was_busy_answers_what_came_on_time_meanwhile() -> None:
    # the node takes nothing for 0.6 s (a slow machine), then the 36 head poses that came
    # meanwhile at once: they were received on time, so each gets its body, late
    events = timeline(1200)
    busy = (12 * 10**9, 12_600_000_000)
    answered, skips = run(events, LAG_S, busy_ns=busy)
    assert answered == list(range(1200)) and not skips
    # told nothing of when they were received, they would look like a burst's
    answered, skips = run(events, LAG_S, busy_ns=busy, tell_received=False)
    assert "head pose arrived late in a burst (catching up)" in skips
