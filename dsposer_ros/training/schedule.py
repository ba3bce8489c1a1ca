"""The learning-rate schedule every trainer here uses (one copy, so the imputer and the body models
anneal alike and resume alike)."""

from __future__ import annotations

import argparse
import math


def lr_at(
    step: int,
    args: argparse.Namespace,
    elapsed_s: float = 0.0,
    origin: tuple[int, float] = (0, 0.0),
) -> float:
    """Linear warm-up (args.warmup steps), then cosine to 5% of args.lr; progress is the larger
    of the step fraction (args.steps) and, with args.max_minutes, the time fraction, so a
    time-capped run still anneals.

    origin (step, elapsed_s) is where the schedule starts: (0, 0) unless a resume restarted it
    (the trainers' --restart-schedule / --resume-schedule restart), then the checkpoint's step and
    training time."""
    step, elapsed_s = step - origin[0], elapsed_s - origin[1]
    if step < args.warmup:
        return args.lr * (step + 1) / args.warmup
    p = (step - args.warmup) / max(1, args.steps - origin[0] - args.warmup)
    if args.max_minutes:
        p = max(p, elapsed_s / (60 * args.max_minutes))
    return args.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))
