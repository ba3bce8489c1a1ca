"""Flow control of bag playback: how far ahead of the graph's answers the player may go."""

from __future__ import annotations

from dsposer_ros.bags.pacing import LeadLimiter

MS = 1_000_000
FRAME = 33 * MS


def test_lead_is_bounded_by_the_answers() -> None:
    lim = LeadLimiter(max_lead_ns=1000 * MS, pause_ns=250 * MS)
    t = 0
    while lim.may_play(t):
        lim.played(t)
        t += FRAME
    assert t == 31 * FRAME  # frames 0..30 played: 990 ms ahead of nothing answered
    lim.answered(19 * FRAME)  # a window of 20 frames
    assert lim.may_play(t)
    played = 0
    while lim.may_play(t):
        lim.played(t)
        t += FRAME
        played += 1
    assert t - FRAME - 19 * FRAME <= 1000 * MS and played == 19


def test_a_pause_in_the_bag_restarts_the_count() -> None:
    """Before a gap the graph resets and never answers the last frames: they cannot hold up."""
    lim = LeadLimiter(max_lead_ns=1000 * MS, pause_ns=250 * MS)
    for i in range(40):
        lim.played(i * FRAME)
    lim.answered(19 * FRAME)  # frames 20..39 will never be answered
    after_gap = 39 * FRAME + 1000 * MS
    assert lim.may_play(after_gap)
    lim.played(after_gap)
    for i in range(1, 31):
        assert lim.may_play(after_gap + i * FRAME)
        lim.played(after_gap + i * FRAME)
    assert not lim.may_play(after_gap + 31 * FRAME)


def test_a_loop_forgets_the_last_pass() -> None:
    lim = LeadLimiter(max_lead_ns=1000 * MS, pause_ns=250 * MS)
    for i in range(100):
        lim.played(i * FRAME)
    lim.restart()
    lim.played(0)
    lim.answered(99 * FRAME)  # a late answer about the previous pass
    for i in range(1, 31):
        assert lim.may_play(i * FRAME)
        lim.played(i * FRAME)
    assert not lim.may_play(31 * FRAME)
