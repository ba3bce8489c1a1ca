"""The pure parts of `dsposer soak`: the fault schedule, recovery, memory and the verdict.

No rclpy: dsposer_ros/evaluation/soak.py drives the graph and hands its records to these.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# One per fault, in the order a run meets them: the node kills are spread out so that each has
# clean input before and after, and a short run (--minutes 5) still meets every kind once.
KINDS = (
    "nan_pose",             # head and hand poses with NaN positions for BAD_POSE_S
    "kill_imputation",      # SIGKILL, then started again as `dsposer up` starts it
    "burst",                # the input stalls for BURST_MESSAGES head periods, then all at once
    "time_jump_forward",    # stamps jump JUMP_S ahead (and stay there)
    "kill_body_generator",
    "hands_stop",           # no hand input for HANDS_STOP_S (a camera that stops)
    "zero_quaternion",      # head and hand orientations (0, 0, 0, 0) for BAD_POSE_S
    "time_jump_backward",   # stamps jump JUMP_S back (stamps already used come again)
    "kill_hand_detection",
)  # fmt: skip
BAD_POSE_S = 1.0
HANDS_STOP_S = 5.0
BURST_MESSAGES = 200
JUMP_S = 10.0
# A window: the imputer's 40 model frames at 30 fps. Recovery must take at most one.
WINDOW_S = 40 / 30.0
# From the first body to the first fault (model sessions warm, RSS start sampled), and from the
# last fault to the end (its recovery and a quiet stretch before the end sample).
WARMUP_S = 20.0
TAIL_S = 20.0
# Faults at least this far apart: a node restart (~2-8 s on 2 busy cores) and its recovery.
MIN_SPACING_S = 20.0
# Memory is flat if a node's RSS at the end is at most start * (1 + fraction) + MB.
RSS_GROWTH_FRACTION = 0.2
RSS_GROWTH_MB = 20.0
# Recovered: bodies again for the head poses published after the fault, steadily: of the head
# poses from that body's on, over STEADY_S, at least STEADY_SHARE got a body.
STEADY_S = 1.0
STEADY_SHARE = 0.9


@dataclass(frozen=True)
class Fault:
    kind: str
    at_s: float  # seconds after the first body


def fault_schedule(
    duration_s: float,
    fault_every_s: float,
    warmup_s: float = WARMUP_S,
    tail_s: float = TAIL_S,
    kinds: Sequence[str] = KINDS,
) -> list[Fault]:
    """Faults every `fault_every_s` (at least MIN_SPACING_S) between the warm-up and the tail,
    the kinds in turn; closer together (down to MIN_SPACING_S) where the run is too short for one
    of each kind at that spacing."""
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown or not kinds:
        raise ValueError(f"fault kinds {unknown or '(none)'}: choose from {', '.join(KINDS)}")
    span = duration_s - warmup_s - tail_s
    if span < 0:
        return []
    spacing = max(min(fault_every_s, span / len(kinds)), MIN_SPACING_S)
    count = int(span / spacing + 1e-9) + 1  # the last one at the tail's start at the latest
    return [Fault(kinds[i % len(kinds)], warmup_s + i * spacing) for i in range(count)]


def recovery_s(
    end: float,
    heads: Sequence[tuple[int, float]],
    bodies: Sequence[tuple[int, float]],
    head_hz: float,
    horizon_s: float,
) -> float | None:
    """Seconds from `end` (steady time) until the bodies answer the head poses published since,
    steadily; None if not within `horizon_s`.

    heads: (stamp ns, published at), in publishing order; bodies: (stamp ns of the head pose it
    answers, arrived at), in arrival order. A body counts only if it arrived after `end` (stamps
    reused after a backward time jump were answered once before)."""
    first = bisect.bisect_right([t for _, t in heads], end)  # published after the end
    post = [s for s, t in heads[first:] if t <= end + horizon_s]
    arrivals = [t for _, t in bodies]
    arrived: dict[int, float] = {}
    for stamp, t in bodies[bisect.bisect_left(arrivals, end) :]:
        if t > end + horizon_s:
            break
        arrived.setdefault(stamp, t)
    steady = max(round(STEADY_S * head_hz), 1)
    for i, stamp in enumerate(post):
        if stamp not in arrived:
            continue
        following = post[i : i + steady]
        if len(following) < steady:
            return None  # the horizon ends before it could be called steady
        if sum(s in arrived for s in following) >= STEADY_SHARE * steady:
            return max(arrived[stamp] - end, 0.0)
    return None


def first_answer_s(
    end: float, heads: Sequence[tuple[int, float]], bodies: Sequence[tuple[int, float]]
) -> float | None:
    """Seconds from `end` to the first body answering a head pose published after it (steady
    or not: with recovery_s it tells a slow start from a ragged one)."""
    first = bisect.bisect_right([t for _, t in heads], end)
    post = {s for s, _ in heads[first:]}
    arrivals = [t for _, t in bodies]
    for stamp, t in bodies[bisect.bisect_left(arrivals, end) :]:
        if stamp in post:
            return t - end
    return None


def rss_mb(pid: int) -> float | None:
    """Resident memory of a process (VmRSS in /proc/PID/status), MB; None once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def rss_limit_mb(start_mb: float) -> float:
    return start_mb * (1 + RSS_GROWTH_FRACTION) + RSS_GROWTH_MB


def verdict(faults: Sequence[dict[str, Any]], nodes: dict[str, dict[str, Any]]) -> list[str]:
    """What failed, one line each (empty: passed).

    faults: {"kind", "at_s", "recovery_s" (None: never)}; nodes: name -> {"deaths" (exit codes
    of exits nobody asked for), "alive_at_end", "rss_mb": {"start", "end"}, "internal_errors"}.
    """
    problems = []
    for name, node in nodes.items():
        for code in node.get("deaths", []):
            problems.append(f"{name} died on its own (exit code {code})")
        if not node.get("alive_at_end", False):
            problems.append(f"{name} is not running at the end")
        rss = node.get("rss_mb", {})
        start, end = rss.get("start"), rss.get("end")
        if start is not None and end is not None and end > rss_limit_mb(start):
            problems.append(
                f"{name} RSS grew {start:.0f} -> {end:.0f} MB (limit {rss_limit_mb(start):.0f})"
            )
        for kind, n in node.get("internal_errors", {}).items():
            problems.append(f"{name}: {n} internal errors ({kind})")
    for f in faults:
        r = f.get("recovery_s")
        if r is None:
            problems.append(f"{f['kind']} at {f['at_s']:.0f} s: no recovery")
        elif r > WINDOW_S:
            problems.append(
                f"{f['kind']} at {f['at_s']:.0f} s: recovery {r:.2f} s > one window "
                f"({WINDOW_S:.2f} s)"
            )
    return problems
