"""Invisible-frame error per take: where one imputer gains or loses against another.

    dsposer imputer-by-take --model models/hand_imputer --against OLD_DIR \
        --subsets test-dataset-1 heldout --regimes cone90 camera --out by_take.json

A subset's mean error hides which motions move it: in session 26 one take of 18 windows made a
whole test cell worse. Per subset and regime, each model's error on invisible frames is split into
frames of a hand never seen in its window (the network answers from the head alone) and the rest
(anchored by a sighting), and then per take; with --against, takes are ranked by the change.
The same windows, regimes and inference path as `dsposer evaluate-imputer`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.generalisation import REGIMES, SUBSETS, regime_visibility, run_imputer
from dsposer_ros.evaluation.imputation import add_window_arguments, load_subset
from dsposer_ros.inference.imputer import HandTrajectoryImputer


def invisible_error_cm(
    imp: HandTrajectoryImputer, head: np.ndarray, hands: np.ndarray, vis: np.ndarray
) -> np.ndarray:  # fmt: skip
    """Wrist position error (N, T, 2) in cm of the imputer's mean."""
    out = run_imputer(imp, head, hands, vis)
    return np.linalg.norm(out.mean[..., :3] - hands[..., :3], axis=-1) * 100.0


def _mean(err: np.ndarray, mask: np.ndarray) -> float | None:
    return float(err[mask].mean()) if mask.any() else None


def split_by_take(errors: dict[str, np.ndarray], vis: np.ndarray, take: np.ndarray) -> dict:
    """Per model: mean error on invisible frames, on frames of a hand never seen in its window
    and on the others; per take the same, with its window and frame counts."""
    invisible = ~vis
    never = invisible.all(axis=1, keepdims=True) & invisible
    anchored = invisible & ~never
    parts = {"all": invisible, "never_seen": never, "anchored": anchored}
    out: dict = {
        "windows": len(vis),
        "invisible_frames": int(invisible.sum()),
        "never_seen_frames": int(never.sum()),
        "models": {
            m: {f"{k}_cm": _mean(e, mask) for k, mask in parts.items()} for m, e in errors.items()
        },
        "takes": [],
    }
    for name in sorted(set(take.tolist())):
        idx = np.flatnonzero(take == name)
        row = {"take": str(name), "windows": len(idx),
               "invisible_frames": int(invisible[idx].sum()),
               "never_seen_frames": int(never[idx].sum())}  # fmt: skip
        for m, e in errors.items():
            row[m] = {f"{k}_cm": _mean(e[idx], mask[idx]) for k, mask in parts.items()}
        out["takes"].append(row)
    return out


def ranked(cell: dict, model: str, against: str) -> list[tuple[float, dict]]:
    """Takes with invisible frames, by the change of `model` against `against` (worst last)."""
    rows = [(r[model]["all_cm"] - r[against]["all_cm"], r) for r in cell["takes"]
            if r["invisible_frames"]]  # fmt: skip
    return sorted(rows, key=lambda x: x[0])


def report(cell: dict, label: str, model: str, against: str | None, show: int) -> list[str]:
    lines = [f"{label}: windows {cell['windows']}, invisible frames {cell['invisible_frames']}, "
             f"in never-seen windows {cell['never_seen_frames']}"]  # fmt: skip
    for m, v in cell["models"].items():
        text = "  ".join(f"{k.removesuffix('_cm')} {x:.2f}" for k, x in v.items() if x is not None)
        lines.append(f"  {m}: {text}")
    if against is None:
        return lines
    rows = ranked(cell, model, against)
    for tag, chosen in (("worse", rows[::-1][:show]), ("better", rows[:show])):
        for d, r in chosen:
            lines.append(f"   {tag:6s} {r['take']:40s} windows {r['windows']:3d} frames "
                         f"{r['invisible_frames']:5d}  {r[against]['all_cm']:6.2f} -> "
                         f"{r[model]['all_cm']:6.2f} ({d:+.2f})")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dsposer imputer-by-take", description=__doc__.split("\n")[0])
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--against", type=Path, default=None, help="a second imputer to compare with")
    p.add_argument("--subsets", nargs="+", default=list(SUBSETS))
    p.add_argument("--regimes", nargs="+", default=["cone90", "camera"], choices=REGIMES)
    p.add_argument("--show", type=int, default=5, help="takes printed each way per cell")
    p.add_argument("--out", type=Path, required=True, help="JSON file")
    add_window_arguments(p)
    args = p.parse_args(argv)
    models = {"model": HandTrajectoryImputer.from_directory(args.model)}
    if args.against is not None:
        models["against"] = HandTrajectoryImputer.from_directory(args.against)
        if models["against"].hand_representation != models["model"].hand_representation:
            raise SystemExit("--model and --against use different hand representations")
    result: dict = {"model": str(args.model), "against": str(args.against or ""), "cells": {}}
    for subset in args.subsets:
        w = load_subset(subset, models["model"], args)
        take = w.take if w.take is not None else np.full(len(w), subset)
        for regime in args.regimes:
            vis = regime_visibility(regime, w)
            errors = {m: invisible_error_cm(imp, w.head, w.hands, vis) for m, imp in models.items()}
            cell = split_by_take(errors, vis, np.asarray(take).astype(str))
            result["cells"][f"{subset}/{regime}"] = cell
            against = "against" if args.against is not None else None
            print("\n".join(report(cell, f"{subset} {regime}", "model", against, args.show)))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
