from __future__ import annotations

from dsposer_ros.signals.rate_slots import RateSlots

MS = 1_000_000


def taken(slots: RateSlots, stamps: list[int]) -> list[int]:
    return [s for s in stamps if slots.take(s)]


def test_a_fast_stream_keeps_one_stamp_per_slot_and_a_slow_one_keeps_all() -> None:
    fast = [i * 4 * MS for i in range(250)]  # 250 Hz for 1 s
    kept = taken(RateSlots(150.0), fast)
    slot = 1e9 / 150
    assert len({s // slot for s in kept}) == len(kept)  # never two in a slot
    assert len(kept) == len({s // slot for s in fast})  # every slot that had one keeps one
    assert 148 <= len(kept) <= 151
    slow = [round(i * 1e9 / 90) for i in range(90)]  # 90 Hz
    assert taken(RateSlots(150.0), slow) == slow
    assert taken(RateSlots(0.0), fast) == fast  # 0: off


def test_a_jump_back_in_time_starts_again_and_reset_forgets() -> None:
    slots = RateSlots(10.0)
    assert taken(slots, [0, 50 * MS, 100 * MS, 150 * MS]) == [0, 100 * MS]
    assert slots.take(20 * MS)  # before the last taken: a new time line
    assert not slots.take(30 * MS)
    slots.reset()
    assert slots.take(40 * MS)
