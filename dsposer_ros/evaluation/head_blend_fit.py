"""Fit the imputer's head-regressor blend on the validation split (inference.head_regressor_blend).

    python -m dsposer_ros.evaluation.head_blend_fit --model models/hand_imputer \
        --regressor models/hand_head_regressor_augmented --write

On the validation windows under every visibility regime of the evaluation (seed 1, as for the
interpolation blend and the variance scale) it runs the imputer with its interpolation blend and
without this one, and the head-only regressor; on the hands not seen in a window it measures how
much the two disagree (rho's reference), then the minimum-MSE weight per rho bin (a bin with
fewer than MIN_BIN hand-windows takes the pooled weight). Windows are weighted so that each
Bandai dataset counts as much as the other (validation is ~90 % dataset-2, and users' content is
like neither). Checks in the report: a two-fold split (each half scored by the other's weights)
and leave-one-dataset-out (fitted on one dataset, scored on the other), per dataset; the blend is
kept only if the two-fold pooled error beats the imputer alone. --write stores
`head_regressor_blend` (weights and the regressor's directory relative to the model's) and
`head_regressor_blend_fit` (the report) in the model's JSON. Never fitted on a test subset.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.generalisation import REGIMES, regime_visibility, run_imputer
from dsposer_ros.evaluation.imputation import add_window_arguments, load_subset
from dsposer_ros.evaluation.metrics import position_error_cm
from dsposer_ros.inference.head_regressor import HeadOnlyRegressor
from dsposer_ros.inference.head_regressor_blend import (
    RHO_EDGES,
    HeadRegressorBlend,
    optimal_weights,
    unseen_hands,
)
from dsposer_ros.inference.imputer import JSON_NAME, HandTrajectoryImputer

POS = slice(0, 3)
MIN_BIN = 20  # hand-windows a rho bin needs for a weight of its own
Cases = list[tuple[np.ndarray, np.ndarray]]  # (visibility, imputer mean) per regime


def fit_blend_weights(cases: Cases, regressed: np.ndarray, truth: np.ndarray, rows: np.ndarray,
                      window_weight: np.ndarray | None = None) -> HeadRegressorBlend:
    """The blend from (visibility, imputer mean) per regime, the regressor's positions and the
    truth, fitted on the windows `rows` (bool, N), each weighted by window_weight (N,)."""
    ww = np.ones(len(rows)) if window_weight is None else np.asarray(window_weight, float)
    em, eh, wt, d2 = [], [], [], []
    for vis, mean in cases:
        hands = (unseen_hands(vis) & rows[:, None, None])[:, 0]
        n, h = np.nonzero(hands)  # (window, hand) pairs never seen
        em.append(mean[n, :, h][..., POS] - truth[n, :, h])  # (K, T, 3)
        eh.append(regressed[n, :, h] - truth[n, :, h])
        d2.append(((regressed[n, :, h] - mean[n, :, h][..., POS]) ** 2).sum(-1).mean(-1))
        wt.append(ww[n])
    em, eh, wt, d2 = (np.concatenate(x) for x in (em, eh, wt, d2))
    if not len(wt) or wt.sum() <= 0:
        raise ValueError("no hand unseen in a window to fit the head-regressor blend on")
    expected = float((wt * d2).sum() / wt.sum())
    sums = np.stack([(em ** 2).sum((-1, -2)), (eh ** 2).sum((-1, -2)),
                     (em * eh).sum((-1, -2))], -1) * wt[:, None]  # (K, 3)
    pooled = optimal_weights(*sums.sum(0))
    b = np.digitize(d2 / expected, RHO_EDGES)
    weights = np.full(len(RHO_EDGES) + 1, float(pooled))
    for k in range(len(weights)):
        if (b == k).sum() >= MIN_BIN:
            weights[k] = float(optimal_weights(*sums[b == k].sum(0)))
    return HeadRegressorBlend(weights, max(expected, 1e-8))


def _errors(cases: dict[str, tuple[np.ndarray, np.ndarray]], regressed: np.ndarray,
            truth: np.ndarray, rows: np.ndarray, blend: HeadRegressorBlend | None
            ) -> dict[str, float]:
    """Invisible-frame position error (cm) per regime and pooled over the regimes' frames."""
    total, count, per = 0.0, 0, {}
    for r, (vis, mean) in cases.items():
        out = mean if blend is None else blend.apply(mean, regressed, vis)
        e = position_error_cm(out[..., POS], truth)[~vis & rows[:, None, None]]
        total, count, per[r] = total + float(e.sum()), count + e.size, float(e.mean())
    return {**per, "pooled": total / max(count, 1)}


def dataset_labels(val) -> np.ndarray:
    """Per window: the Bandai dataset ('dataset-1', 'dataset-2') or 'other'."""
    take = np.asarray(val.take if val.take is not None else ["other"] * len(val)).astype(str)
    return np.where(np.char.startswith(take, "dataset-1_"), "dataset-1",
                    np.where(np.char.startswith(take, "dataset-2_"), "dataset-2", "other"))


def balanced_weights(labels: np.ndarray) -> np.ndarray:
    """Window weights that give every label the same total weight (mean weight 1)."""
    names, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
    w = (len(labels) / (len(names) * counts))[inverse]
    return w


def fit_head_blend(imp: HandTrajectoryImputer, regressor: HeadOnlyRegressor, val,
                   regimes: tuple[str, ...] = REGIMES, seed: int = 0
                   ) -> tuple[HeadRegressorBlend | None, dict]:
    """The blend fitted on val (an evaluation.generalisation.EvalWindows) and a report."""
    truth = val.hands[..., POS]
    regressed = regressor.predict(val.head)
    cases = {}
    for r in regimes:
        vis = regime_visibility(r, val, seed=1)
        cases[r] = (vis, run_imputer(imp, val.head, val.hands, vis, head_blend=False).mean)
    labels = dataset_labels(val)
    ww = balanced_weights(labels)
    every = np.ones(len(val), bool)
    half = np.random.default_rng(seed).permutation(len(val)) < len(val) // 2
    groups = {"all": every, **{str(d): labels == d for d in np.unique(labels)}}
    two_fold = {}
    for g, sel in groups.items():
        alone = _errors(cases, regressed, truth, sel, None)
        folds = [_errors(cases, regressed, truth, ~f & sel,
                         fit_blend_weights(list(cases.values()), regressed, truth, f, ww))
                 for f in (half, ~half)]
        two_fold[g] = {"alone_cm": alone, "blend_cm": {k: float(np.mean([f[k] for f in folds]))
                                                       for k in alone}}
    leave_one_out = {}
    for d in np.unique(labels):
        others = labels != d
        if others.any() and (~others).any():
            table = fit_blend_weights(list(cases.values()), regressed, truth, others)
            leave_one_out[str(d)] = {
                "alone_cm": _errors(cases, regressed, truth, ~others, None),
                "blend_cm": _errors(cases, regressed, truth, ~others, table),
                "weights": table.weights.tolist()}
    blend = fit_blend_weights(list(cases.values()), regressed, truth, every, ww)
    keep = two_fold["all"]["blend_cm"]["pooled"] < two_fold["all"]["alone_cm"]["pooled"]
    report = {
        "source": f"validation split, regimes {', '.join(regimes)} (seed 1), invisible-frame "
                  "position error pooled over frames; the Bandai datasets weighted equally",
        "windows": len(val), "windows_by_dataset": {str(d): int((labels == d).sum())
                                                    for d in np.unique(labels)},
        "two_fold": two_fold, "leave_one_dataset_out": leave_one_out,
        "in_sample_cm": _errors(cases, regressed, truth, every, blend), "kept": keep,
    }
    return (blend if keep else None), report


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Fit the imputer's head-regressor blend on val.")
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--regressor", type=Path,
                   default=Path("models/hand_head_regressor_augmented"),
                   help="the head-only regressor to blend with (its folder)")
    p.add_argument("--regimes", nargs="+", default=list(REGIMES), choices=REGIMES)
    add_window_arguments(p)
    p.add_argument("--write", action="store_true", help="store the blend in the model's JSON")
    args = p.parse_args(argv)
    imp = HandTrajectoryImputer.from_directory(args.model)
    regressor = HeadOnlyRegressor.from_directory(args.regressor)
    blend, report = fit_head_blend(imp, regressor, load_subset("val", imp, args),
                                   tuple(args.regimes))
    for g, res in report["two_fold"].items():
        print(f"two-fold, {g}: " + "  ".join(
            f"{r} {res['alone_cm'][r]:.2f}->{res['blend_cm'][r]:.2f}" for r in res["alone_cm"]))
    for d, res in report["leave_one_dataset_out"].items():
        print(f"fitted without {d}, scored on it: " + "  ".join(
            f"{r} {res['alone_cm'][r]:.2f}->{res['blend_cm'][r]:.2f}" for r in res["alone_cm"]))
    print(f"weights by rho bin: {None if blend is None else blend.weights.round(3).tolist()}; "
          f"kept: {report['kept']}")
    if args.write:
        jp = args.model / JSON_NAME
        meta = json.loads(jp.read_text())
        rel = os.path.relpath(args.regressor.resolve(), args.model.resolve())
        meta["head_regressor_blend"] = (None if blend is None
                                        else {"regressor": rel, **blend.to_dict()})
        meta["head_regressor_blend_fit"] = report
        jp.write_text(json.dumps(meta, indent=1) + "\n")
        print(f"wrote head_regressor_blend into {jp}")
    all_ = report["two_fold"]["all"]
    print(json.dumps({"alone_cm": all_["alone_cm"]["pooled"],
                      "blend_cm": all_["blend_cm"]["pooled"], "kept": report["kept"]}))


if __name__ == "__main__":
    main()
