"""`dsposer evaluate-body`: the body generator's evaluation table (DSPoser Table 1) per visibility
regime and subset, numpy + onnxruntime only.

    dsposer evaluate-body --generator models/body_generator --regressor models/body_regressor
    dsposer evaluate-body --generator models/body_regressor --max-windows 32 --ablations none

Rows and how each is made: evaluation/body_rows.py. Top-level "rows" is the paper's setting (the
90-degree cone, whole test split); "by_regime" maps cone90 / camera / random35 / random70 to
{"hand_visible_share", "windows", "rows"} on the whole test split, "by_subset" likewise
test-dataset-1 / test-dataset-2 (the test split by dataset) and heldout / unseen_content (their
own splits) at the 90-degree cone. The live rows (dsposer_live, regression_live:
evaluation/body_live.py) score what the live graph publishes on the same windows. Each row has
the body_metrics keys with _ci95 (95% CI over takes) and gap_recovered = (head_only - row) /
(head_only - dense_hands) MPJPE. Writes GENERATOR/body_metrics_test.json (NaN as null) and the
Markdown beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.errors import ModelError
from dsposer_ros.evaluation.body_live import ALL_LIVE_ROWS, LIVE_ROWS, live_metrics
from dsposer_ros.evaluation.body_rows import (
    ABLATIONS,
    PAPER_REGIME,
    REGIME_FREE,
    REGIMES,
    ROW_ORDER,
    SUBSETS,
    Models,
    TruthWindows,
    hand_visible_share,
    load_truth,
    row_metrics,
    subsample,
    subset_masks,
    summarise_rows,
)
from dsposer_ros.evaluation.generalisation import regime_visibility, run_imputer
from dsposer_ros.inference.body_generator import load_body_generator
from dsposer_ros.inference.hand_prior import fit_head_relative_mean


def selected_rows(ablations: list[str], only: list[str] | None = None) -> list[str]:
    """Rows to run: every non-ablation row, plus the named ablations ("all", "none" or names);
    only: of those, just these."""
    if ablations == ["all"]:
        chosen = set(ABLATIONS)
    elif ablations in (["none"], []):
        chosen = set()
    else:
        unknown = sorted(set(ablations) - set(ABLATIONS))
        if unknown:
            raise ValueError(f"unknown ablations {unknown}; expected names of {ABLATIONS}")
        chosen = set(ablations)
    if only:
        unknown = sorted(set(only) - set(ROW_ORDER))
        if unknown:
            raise ValueError(f"unknown rows {unknown}; expected names of {ROW_ORDER}")
    return [r for r in ROW_ORDER if (r not in ABLATIONS or r in chosen) and (not only or r in only)]


def regime_cell(
    models: Models, w: TruthWindows, regime: str, rows: list[str], seed: int, fixed: dict,
    live: tuple[str, ...] = (), stride: int = 20,
) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """Per-window metrics of every row on windows w under a regime (regime-free rows from
    `fixed` when given, else computed), the live rows (evaluation.body_live) and the regime's
    hand-visible share."""
    vis = regime_visibility(regime, w.eval_windows(), seed=seed)
    imputed = run_imputer(models.imputer, w.head, w.hands, vis)
    per = {}
    for r in rows:
        if r in REGIME_FREE and r in fixed:
            per[r] = fixed[r]
        else:
            per[r] = row_metrics(r, models, w, vis, imputed, seed)
            if r in REGIME_FREE:
                fixed[r] = per[r]
    if live:
        per.update(live_metrics(models, w, regime, stride, seed, live))
    return per, hand_visible_share(vis)


def evaluate(models: Models, args: Any) -> dict:
    """The whole table (see the module docstring); args as main() parses them."""
    rows, skipped = [], {}
    for r in selected_rows(args.ablations, args.rows):
        try:
            if r in ABLATIONS:
                models.ablation(r)
            if r == "dsposer_refined":
                models.refined()
            rows.append(r)
        except ModelError as err:  # e.g. the embedding on a model never trained with it
            skipped[r] = " ".join(str(err).split())
    live = tuple(r for r in ALL_LIVE_ROWS if r in args.live)
    window = int(models.generator.window)
    test = subsample(load_truth(args.split, window, args.stride, args.cache_dir), args.max_windows)
    fixed: dict[str, dict[str, np.ndarray]] = {}
    per_regime, shares = {}, {}
    for regime in dict.fromkeys([PAPER_REGIME, *args.regimes]):
        cell = regime_cell(models, test, regime, rows, args.seed, fixed, live, args.stride)
        per_regime[regime], shares[regime] = cell
    paper = per_regime[PAPER_REGIME]
    result: dict[str, Any] = {
        "split": args.split,
        "paper_regime": PAPER_REGIME,
        "windows": len(test),
        "hand_visible_share": shares[PAPER_REGIME],
        "rows": summarise_rows(paper, test.take),
        "by_regime": {
            r: {
                "hand_visible_share": shares[r],
                "windows": len(test),
                "rows": summarise_rows(per_regime[r], test.take),
            }
            for r in args.regimes
        },
        "by_subset": {},
        "skipped_rows": skipped,
    }
    vis = regime_visibility(PAPER_REGIME, test.eval_windows(), seed=args.seed)
    for name, mask in subset_masks(test.take).items():
        if name in args.subsets and args.split == "test":
            result["by_subset"][name] = {
                "hand_visible_share": hand_visible_share(vis[mask]),
                "windows": int(mask.sum()),
                "rows": summarise_rows(paper, test.take, mask) if mask.any() else {},
            }
    for split in (s for s in args.subsets if not s.startswith("test-")):
        w = subsample(load_truth(split, window, args.stride, args.cache_dir), args.max_windows)
        per, share = regime_cell(models, w, PAPER_REGIME, rows, args.seed, {}, live, args.stride)
        result["by_subset"][split] = {
            "hand_visible_share": share,
            "windows": len(w),
            "rows": summarise_rows(per, w.take),
        }
    return result


def load_models(args: Any) -> Models:
    from dsposer_ros.data.windows import load_windows
    from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec
    from dsposer_ros.inference.imputer import HandTrajectoryImputer

    generator = load_body_generator(args.generator, args.threads)
    same = Path(args.regressor).resolve() == Path(args.generator).resolve()
    regressor = generator if same else load_body_generator(args.regressor, args.threads)
    imputer = HandTrajectoryImputer.from_directory(
        args.imputer, threads=args.threads, head_blend=getattr(args, "imputer_head_blend", False)
    )
    forward_axis = int(imputer.meta.get("forward_axis", 0))
    val = load_windows(
        "val", window=int(generator.window), stride=args.stride, cache_dir=args.cache_dir
    )
    prior = fit_head_relative_mean(
        np.asarray(val.head, np.float64), np.asarray(val.hands, np.float64), forward_axis
    )
    return Models(
        Path(args.generator),
        generator,
        regressor,
        imputer,
        OnnxBodyCodec(args.vqvae, threads=args.threads),
        prior,
        forward_axis,
        args.threads,
    )


def merge_rows(table: dict, new: dict) -> dict:
    """table with the rows of `new` written into its top-level rows and into each regime and
    subset cell `new` has (rows it does not have are kept; gap_recovered recomputed)."""
    from dsposer_ros.evaluation.body_rows import gap_recovered

    def merge(old: dict, rows: dict) -> None:
        old.update(rows)
        order = [*(r for r in ROW_ORDER if r in old), *(r for r in old if r not in ROW_ORDER)]
        for name in order:  # table order again: a new row among the others
            old[name] = old.pop(name)
        for name, g in gap_recovered(old).items():
            old[name]["gap_recovered"] = g

    if table.get("split") != new.get("split") or table.get("seed") != new.get("seed"):
        raise ValueError("--merge-into: the table is of another split or seed")
    merge(table["rows"], new["rows"])
    for kind in ("by_regime", "by_subset"):
        for cell, value in new.get(kind, {}).items():
            if cell in table.get(kind, {}):
                merge(table[kind][cell]["rows"], value["rows"])
            else:
                table.setdefault(kind, {})[cell] = value
    table.setdefault("merged", []).append(
        {"rows": sorted(new["rows"]), "cells": sorted([*new.get("by_regime", {}),
                                                       *new.get("by_subset", {})]),
         "seconds": new.get("seconds")}
    )  # fmt: skip
    return table


def build_parser():
    import argparse

    p = argparse.ArgumentParser(
        prog="dsposer evaluate-body",
        description="Body generation metrics (DSPoser Table 1) per regime and subset.",
    )
    p.add_argument(
        "--generator",
        type=Path,
        default=Path("models/body_generator"),
        help="the main model (any kind load_body_generator reads)",
    )
    p.add_argument("--regressor", type=Path, default=Path("models/body_regressor"))
    p.add_argument("--imputer", type=Path, default=Path("models/hand_imputer"))
    p.add_argument(
        "--imputer-head-blend",
        action="store_true",
        help="the imputer with its opt-in head-regressor blend (inference/head_regressor_blend.py)",
    )
    p.add_argument("--vqvae", type=Path, default=Path("models/body_vqvae"))
    p.add_argument(
        "--ablations",
        nargs="+",
        default=["all"],
        help=f"'all', 'none' or names of {', '.join(ABLATIONS)}",
    )
    p.add_argument(
        "--live",
        nargs="*",
        default=list(LIVE_ROWS),
        choices=ALL_LIVE_ROWS,
        help="live rows (stride 1, newest frame, smoothed as config/live.yaml); none: --live",
    )
    p.add_argument(
        "--rows",
        nargs="+",
        default=None,
        help="run only these rows (default: every row, the ablations as --ablations says)",
    )
    p.add_argument(
        "--merge-into",
        type=Path,
        default=None,
        help="write the rows run into this existing table (JSON; its other rows and cells kept, "
        "its .md rewritten) instead of a new file",
    )
    p.add_argument("--regimes", nargs="+", default=list(REGIMES), choices=REGIMES)
    p.add_argument("--subsets", nargs="*", default=list(SUBSETS), choices=SUBSETS)
    p.add_argument("--split", default="test", help="split of the top-level rows and regimes")
    p.add_argument("--stride", type=int, default=20, help="window stride (paper T_s = 20)")
    p.add_argument("--max-windows", type=int, default=0, help="at most this many per split")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="JSON file (default GENERATOR/body_metrics_SPLIT.json; .md beside it)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    import json
    import time

    from dsposer_ros.evaluation.body_table import finite_or_none, to_markdown

    args = build_parser().parse_args(argv)
    t0 = time.monotonic()
    models = load_models(args)
    result = evaluate(models, args)
    result = {
        "generator": str(args.generator),
        "generator_kind": models.generator.kind,
        "regressor": str(args.regressor),
        "imputer": str(args.imputer),
        "vqvae": str(args.vqvae),
        "head_only_from": str(
            args.generator if models.head_only_source() is models.generator else args.regressor
        ),
        "window": int(models.generator.window),
        "stride": args.stride,
        "max_windows": args.max_windows,
        "seed": args.seed,
        **result,
        "seconds": round(time.monotonic() - t0, 1),
    }
    out = args.out or Path(args.generator) / f"body_metrics_{args.split}.json"
    if args.merge_into is not None:
        out, result = args.merge_into, merge_rows(json.loads(args.merge_into.read_text()), result)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(finite_or_none(result), indent=1) + "\n")
    md = to_markdown(result)
    out.with_suffix(".md").write_text(md)
    print(md)
    print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
