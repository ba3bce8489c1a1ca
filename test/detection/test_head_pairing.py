"""Hands paired with the head pose of their stamp, whatever order the two topics arrive in."""

from __future__ import annotations

import numpy as np

from dsposer_ros.detection.head_pairing import HeadPairing

PERIOD = 33_333_333
TOLERANCE = 20_000_000
QUAT = np.array([0.0, 0.0, 0.0, 1.0])


def run(order: list[tuple[str, int]]) -> list[tuple[int, float | None]]:
    """Feed ("head" | "hands", stamp) events; -> (hand stamp, x of its head pose or None)."""
    pairing = HeadPairing(TOLERANCE)
    out = []
    for kind, stamp in order:
        if kind == "head":
            events = pairing.add_head(stamp, np.array([stamp * 1e-9, 0.0, 1.6]), QUAT)
        else:
            events = pairing.add_hands(stamp, stamp)
        out += [(item, _x(head)) for item, head in events.decided]
    return out + [(item, _x(head)) for item, head in pairing.flush().decided]


def _x(head: tuple[np.ndarray, np.ndarray] | None) -> float | None:
    return None if head is None else float(head[0][0])


def test_pairing_does_not_depend_on_arrival_order() -> None:
    heads = [("head", i * PERIOD + 3_000_000 * (i % 2)) for i in range(80) if i not in (30, 31)]
    hands = [("hands", i * PERIOD) for i in range(80)]
    interleaved = [e for pair in zip(heads, hands, strict=False) for e in pair]
    interleaved += hands[len(heads) :]
    reference = run(interleaved)
    assert [stamp for stamp, _ in reference] == [i * PERIOD for i in range(80)]
    assert reference[30][1] is None and reference[31][1] is None  # no head pose near
    assert reference[29][1] == (29 * PERIOD + 3_000_000) * 1e-9
    rng = np.random.default_rng(0)
    orders = [heads + hands, hands + heads]
    for _ in range(5):
        kinds = rng.permutation(["head"] * len(heads) + ["hands"] * len(hands))
        h, g = iter(heads), iter(hands)
        orders.append([next(h) if k == "head" else next(g) for k in kinds])
    for order in orders:
        assert run(order) == reference


def test_nearest_pose_wins_and_waits_for_the_stream_to_pass() -> None:
    pairing = HeadPairing(TOLERANCE)
    pairing.add_head(0, np.zeros(3), QUAT)
    assert not pairing.add_hands(10_000_000, "a").decided  # a nearer pose may come
    decided = pairing.add_head(12_000_000, np.ones(3), QUAT).decided
    assert decided[0][0] == "a" and decided[0][1][0][0] == 1.0


def test_a_bag_loop_in_either_order() -> None:
    one_pass = list(range(10))
    heads = [("head", i * PERIOD) for i in one_pass]
    hands = [("hands", i * PERIOD) for i in one_pass]
    # Hands of the second pass arrive before its head poses, and the other way round.
    hands_first = heads + hands + hands + heads
    heads_first = [e for pair in zip(heads, hands, strict=True) for e in pair] + heads + hands
    for order in (hands_first, heads_first):
        out = run(order)
        assert len(out) == 20 and all(x is not None for _, x in out), out


def test_a_stray_old_hand_does_not_stall_the_stream() -> None:
    order = [("head", i * PERIOD) for i in range(5)] + [("hands", i * PERIOD) for i in range(5)]
    order.append(("hands", 0))  # an old message again, not a loop: the heads go on
    for i in range(5, 100):
        order += [("head", i * PERIOD), ("hands", i * PERIOD)]
    out = run(order)
    assert len(out) == 101
    assert all(x is not None for stamp, x in out if stamp >= 5 * PERIOD)
