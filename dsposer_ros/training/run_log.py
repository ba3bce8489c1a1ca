"""What every trainer's loop reports, in one place: the progress bar, DIR/log.jsonl, the time cap.

Only the main rank writes (and runs the evaluation, which is rank 0's alone); every rank keeps
the records it made, so tests and callers see the same curve from any rank.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from dsposer_ros.training.distributed import DistContext


def out_of_time(args: argparse.Namespace, elapsed_s: float, origin_s: float = 0.0) -> bool:
    """True once this run has trained --max-minutes (counted from origin_s, a restart's start)."""
    return args.max_minutes is not None and elapsed_s - origin_s > 60 * args.max_minutes


class RunLog:
    def __init__(
        self, out: Path, ctx: DistContext, args: argparse.Namespace, initial: int, desc: str
    ) -> None:
        self.ctx, self.args = ctx, args
        self.file = (out / "log.jsonl").open("a") if ctx.is_main else None
        quiet = getattr(args, "no_progress", False) or not ctx.is_main
        self.bar = tqdm(total=args.steps, initial=initial, desc=desc, mininterval=5.0,
                        disable=quiet)  # fmt: skip
        self.records: list[dict] = []

    def due(self, step: int, timed_out: bool) -> bool:
        """An evaluation step: every --eval-every steps, the last step and a time-capped stop."""
        return step % self.args.eval_every == 0 or step == self.args.steps or timed_out

    def record(
        self, rec: dict, evaluate: Callable[[], dict] | None, save: Callable[[], None]
    ) -> None:
        """Keep rec; on the main rank add evaluate()'s figures, write the line and checkpoint."""
        if self.ctx.is_main:
            if evaluate is not None:
                rec.update(evaluate())
            assert self.file is not None
            self.file.write(json.dumps(rec) + "\n")
            self.file.flush()
            tqdm.write(json.dumps(rec))
            save()
        self.records.append(rec)

    def stopping(self, step: int) -> None:
        if self.ctx.is_main:
            tqdm.write(f"stopping at step {step}: --max-minutes reached")

    def close(self, save: Callable[[], None]) -> list[dict]:
        """End of the run: the bar, a last checkpoint, the file; the records kept."""
        self.bar.close()
        save()
        if self.file is not None:
            self.file.close()
        return self.records
