"""Where a fault's recovery goes: for each stage of the chain, when it was past the fault.

The soak judges recovery on the bodies alone (soak_faults.recovery_s); when one is slow, this
says which node held it up. Every message of the chain is stamped with the head pose it answers
(graph.Topic), so the soak listens to each stage's topic too (raw: the header stamp only) and,
per fault, reports for each stage the seconds from the fault's end to its first message
answering a head pose published after that end, and how many messages it sent before that one
(after a burst: the answers to the backlog). A stage late by about as much as the stage before
it only passed the delay on.
"""

from __future__ import annotations

import bisect
import time
from collections.abc import Sequence
from typing import Any

# (stage, topic, type): the node that publishes each topic, source first; the bodies come from
# the soak's BodyWatch
STAGES = (
    ("hand_detection", "/hands/observations", "dsposer_msgs/msg/HandObservations"),
    ("imputation", "/hands/imputed", "dsposer_msgs/msg/ImputedHandTrajectory"),
)


def first_fresh_answer(end: float, heads: Sequence[tuple[int, float]],
                       arrivals: Sequence[tuple[int, float]]) -> tuple[float | None, int]:
    """(seconds from `end` to the first message answering a head pose published after it, or
    None; messages that arrived after `end` before it). heads: (stamp ns, published at) in
    publishing order; arrivals: (stamp ns, arrived at) in arrival order."""
    first = bisect.bisect_right([t for _, t in heads], end)
    fresh = {s for s, _ in heads[first:]}
    times = [t for _, t in arrivals]
    start = bisect.bisect_left(times, end)
    for n, (stamp, t) in enumerate(arrivals[start:]):
        if stamp in fresh:
            return t - end, n
    return None, len(arrivals) - start


class StageTrace:
    """Arrivals (header stamp, steady s) of each stage's messages, on a node of the caller's."""

    def __init__(self, node: Any, qos: Any) -> None:
        from dsposer_ros.ros.monitor_node import header_stamp_ns
        from dsposer_ros.ros.msg_types import message_class

        self.arrivals: dict[str, list[tuple[int, float]]] = {s: [] for s, _, _ in STAGES}
        for stage, topic, msgtype in STAGES:
            def on_message(data: bytes, into: list = self.arrivals[stage]) -> None:
                stamp = header_stamp_ns(data)
                if stamp is not None:
                    into.append((stamp, time.monotonic()))

            node.create_subscription(message_class(msgtype), topic, on_message, qos, raw=True)

    def by_stage(self, end: float, heads: Sequence[tuple[int, float]],
                 bodies: Sequence[tuple[int, float]]) -> dict[str, dict[str, float | int | None]]:
        """Per stage (the bodies last): first fresh answer after `end` and the messages before."""
        out = {}
        streams = {**self.arrivals, "body_generator": bodies}
        for stage, arrivals in streams.items():
            s, n = first_fresh_answer(end, heads, sorted(arrivals, key=lambda a: a[1]))
            out[stage] = {"first_fresh_s": None if s is None else round(s, 3),
                          "messages_before": n}
        return out


def stage_summary(by_stage: dict[str, dict[str, float | int | None]]) -> str:
    """One line: `hand_detection 0.05 s (3) -> imputation 0.31 s (12) -> body_generator ...`."""
    parts = []
    for stage, v in by_stage.items():
        s = v["first_fresh_s"]
        parts.append(f"{stage} {'never' if s is None else f'{s:.2f} s'} ({v['messages_before']})")
    return " -> ".join(parts)
