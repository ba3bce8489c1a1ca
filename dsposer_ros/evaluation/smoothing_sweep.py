"""`dsposer sweep-smoothing`: choose the live graph's output smoothing on a split (validation by
default), not on a bag or the test split.

    dsposer sweep-smoothing --split val --out docs/benchmarks/smoothing_val.json

The live rows of the evaluation (evaluation/body_live.py: a window per frame, each body its
window's newest frame) are generated once per row; each One Euro setting (MIN_CUTOFF_HZ:BETA:
DERIVATIVE_CUTOFF_HZ, or off) is then applied to the same streams and scored: MPJPE, MPJVE and
jitter against the ground truth's. Per row the choice is the setting of least MPJPE among those
whose jitter is at most --jitter-limit times the ground truth's (issue 10's 2x); the command
prints a table and a JSON line, and writes the JSON file.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.body_live import (
    ALL_LIVE_ROWS,
    LIVE_ROWS,
    LIVE_SMOOTHING,
    live_streams,
    score_live,
)
from dsposer_ros.evaluation.body_metrics import mean_ci95
from dsposer_ros.evaluation.body_rows import PAPER_REGIME, REGIMES, load_truth, subsample
from dsposer_ros.signals.one_euro import parse_one_euro as parse_setting

DEFAULT_SETTINGS = (
    "off", "1:2:5", "0.5:2:5", "2:2:5", "4:2:5", "1:0.5:5", "1:8:5", "0.5:0.5:5", "2:8:5",
    "1:2:1", "1:2:10",
)  # fmt: skip


def choose(scores: dict[str, dict[str, float]], jitter_limit: float) -> str | None:
    """The setting of least MPJPE whose jitter is within jitter_limit x the ground truth's."""
    ok = [s for s, m in scores.items() if m["jitter"] <= jitter_limit * m["jitter_gt"]]
    return min(ok, key=lambda s: scores[s]["mpjpe_cm"]) if ok else None


def sweep(models, w, regime: str, stride: int, seed: int, rows: tuple[str, ...],
          settings: list[str]) -> dict[str, dict[str, dict[str, float]]]:  # fmt: skip
    """Row -> setting -> metrics (mean over takes of the take's mean over its windows)."""
    t = int(models.generator.window)
    runs, streams = live_streams(models, w, regime, stride, seed, rows)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for row in rows:
        out[row] = {}
        for text in settings:
            m = score_live(w, runs, streams[row], stride, t, parse_setting(text))
            keys = ("mpjpe_cm", "mpjve_cm_s", "jitter", "jitter_gt")
            # the mean of take means, as evaluate-body's table (takes weigh the same)
            out[row][text] = {k: mean_ci95(m[k], w.take)[0] for k in keys}
            out[row][text]["jitter_ratio_takes"] = take_ratio_quantiles(m, w.take)
    return out


def take_ratio_quantiles(m: dict, take: np.ndarray) -> dict[str, float]:
    """Quantiles over takes of a take's jitter over its ground truth's: flicker shows on slow
    takes that the mean over takes hides (held-out styles on the test split)."""
    _, inverse = np.unique(np.asarray(take), return_inverse=True)
    count = np.bincount(inverse)
    ratio = (np.bincount(inverse, m["jitter"]) / count) / (np.bincount(inverse, m["jitter_gt"])
                                                           / count)  # fmt: skip
    return {f"p{q}": float(np.percentile(ratio, q)) for q in (50, 90)} | {"max": float(ratio.max())}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dsposer sweep-smoothing", description=__doc__.split("\n")[0])
    p.add_argument("--generator", type=Path, default=Path("models/body_generator"))
    p.add_argument("--regressor", type=Path, default=Path("models/body_regressor"))
    p.add_argument("--imputer", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--vqvae", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--split", default="val")
    p.add_argument("--regime", default=PAPER_REGIME, choices=REGIMES)
    p.add_argument("--rows", nargs="+", default=list(LIVE_ROWS), choices=ALL_LIVE_ROWS)
    p.add_argument("--settings", nargs="+", default=list(DEFAULT_SETTINGS))
    p.add_argument("--jitter-limit", type=float, default=2.0, help="x the ground truth's jitter")
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--max-windows", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None, help="JSON file (default: none)")
    return p


def main(argv: list[str] | None = None) -> int:
    from dsposer_ros.evaluation.body_generation import load_models

    args = build_parser().parse_args(argv)
    for text in args.settings:
        parse_setting(text)  # fail before the minutes of generation
    t0 = time.monotonic()
    models = load_models(args)
    w = subsample(load_truth(args.split, int(models.generator.window), args.stride,
                             args.cache_dir), args.max_windows)  # fmt: skip
    scores = sweep(models, w, args.regime, args.stride, args.seed, tuple(args.rows),
                   args.settings)  # fmt: skip
    current = ":".join(f"{v:g}" for v in LIVE_SMOOTHING)
    print(f"split {args.split}, {args.regime}, {len(w)} windows; config/live.yaml: {current}")
    print("| row | smoothing | MPJPE cm | MPJVE cm/s | jitter | x ground truth | takes' x p90 "
          "/ max |")
    print("|---|---|---|---|---|---|---|")
    for row, by_setting in scores.items():
        for text, m in by_setting.items():
            ratio, takes = m["jitter"] / m["jitter_gt"], m["jitter_ratio_takes"]
            print(f"| {row} | {text} | {m['mpjpe_cm']:.3f} | {m['mpjve_cm_s']:.2f} | "
                  f"{m['jitter']:.3f} | {ratio:.2f} | {takes['p90']:.2f} / "
                  f"{takes['max']:.2f} |")  # fmt: skip
    result = {
        "benchmark": "sweep_smoothing", "split": args.split, "regime": args.regime,
        "windows": len(w), "jitter_limit": args.jitter_limit, "config_live": current,
        "scores": scores,
        "chosen": {row: choose(s, args.jitter_limit) for row, s in scores.items()},
        "seconds": round(time.monotonic() - t0, 1),
    }  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
