"""Fit the imputer's interpolation blend on the validation split (inference.interpolation_blend).

    python -m dsposer_ros.evaluation.blend_fit --model models/hand_imputer --write

On the validation windows under every visibility regime of the evaluation (seed 1, as for the
variance scale) it runs the network without the blend, tabulates interpolation's squared error
per coordinate by gap geometry and the hand's speed at the gap's edges, then scores a grid of
strengths k by the invisible-frame position error pooled over the regimes' frames (the variance
scale pools them the same way). The best k is kept only if it beats the network alone;
otherwise the model gets no blend. --write stores `interpolation_blend` (tables, speed edges, k)
and `interpolation_blend_fit` (grid, source) in the model's JSON. Never fitted on a test subset.
--observation-check RUNS gives the blend the per-window check of inference.observation_check
with RUNS pseudo-runs and each method's mean run ratio on val as its expected ratio (its k stays
the one fitted without the check) and reports val with and without;
with --check-only the model's blend and fit report are kept and only the check is added.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.generalisation import REGIMES, regime_visibility, run_imputer
from dsposer_ros.evaluation.imputation import add_window_arguments, load_subset
from dsposer_ros.evaluation.metrics import position_error_cm
from dsposer_ros.inference.hand_prior import hand_prior
from dsposer_ros.inference.imputer import JSON_NAME, HandTrajectoryImputer
from dsposer_ros.inference.interpolation_blend import (
    INTERPOLANTS,
    SPEED_EDGES_M,
    InterpolationBlend,
    edge_speed_bucket,
    fit_speed_tables,
    gap_geometry,
)

POS = slice(0, 3)
GRID = tuple(float(2 ** (i / 2)) for i in range(-2, 15))  # 0.5 .. 128


def fit_blend(imp: HandTrajectoryImputer, val, regimes: tuple[str, ...] = REGIMES,
              grid: tuple[float, ...] = GRID, speed_edges: tuple[float, ...] = SPEED_EDGES_M,
              interpolant: str = "world") -> tuple[InterpolationBlend | None, dict]:
    """The blend fitted on val (an evaluation.generalisation.EvalWindows) and a report;
    interpolant: what the model is blended with (InterpolationBlend.interpolant)."""
    if imp.prior_offsets is None:
        raise ValueError("the interpolation blend needs a residual (format 2) model")
    cases = []
    for r in regimes:
        vis = regime_visibility(r, val, seed=1)
        out = run_imputer(imp, val.head, val.hands, vis, blend=False)
        prior = hand_prior(val.head, val.hands, vis, imp.prior_offsets, imp.canon.forward_axis,
                           interpolant)
        cases.append((r, vis, out, prior))
    nearest, span, bucket, sq = [], [], [], []
    for _, vis, _, prior in cases:
        d, s, anchored = gap_geometry(vis)
        m = anchored & ~vis
        nearest.append(d[m])
        span.append(s[m])
        b = (edge_speed_bucket(val.hands, vis, speed_edges) if speed_edges
             else np.zeros_like(d))
        bucket.append(b[m])
        sq.append(((prior[..., POS] - val.hands[..., POS]) ** 2).mean(-1)[m])
    n_buckets = len(speed_edges) + 2 if speed_edges else 1
    table = fit_speed_tables(np.concatenate(nearest), np.concatenate(span),
                             np.concatenate(bucket), np.concatenate(sq), n_buckets)

    def pooled(k: float | None) -> tuple[float, dict[str, float]]:
        total, count, per = 0.0, 0, {}
        for r, vis, out, prior in cases:
            mean = out.mean if k is None else InterpolationBlend(
                table, k, speed_edges, interpolant=interpolant).apply(
                out.mean, prior, vis, out.total, val.hands)
            e = position_error_cm(mean[..., POS], val.hands[..., POS])[~vis]
            total, count, per[r] = total + float(e.sum()), count + e.size, float(e.mean())
        return total / max(count, 1), per

    base, base_per = pooled(None)
    scores = [(k, *pooled(k)) for k in grid]
    best_k, best, best_per = min(scores, key=lambda s: s[1])
    report = {
        "source": f"validation split, regimes {', '.join(regimes)} (seed 1), invisible-frame "
                  "position error pooled over frames",
        "speed_edges_m": list(speed_edges),
        "without_blend_cm": base, "without_blend_by_regime_cm": base_per,
        "grid": [{"strength": k, "pooled_cm": e, "by_regime_cm": p} for k, e, p in scores],
        "chosen_strength": best_k if best < base else None,
        "chosen_cm": best if best < base else base,
        "chosen_by_regime_cm": best_per if best < base else base_per,
    }
    return (InterpolationBlend(table, best_k, speed_edges, interpolant=interpolant)
            if best < base else None), report


def fit_check_expected_ratio(imp: HandTrajectoryImputer, val, blend: InterpolationBlend,
                             regimes: tuple[str, ...]) -> tuple[float, float]:
    """The observation check's mean run ratio of the model and of interpolation on val, pooled
    over the regimes' hidden runs (seed 1), with this blend's interpolation variances."""
    kept, imp.blend = imp.blend, blend
    try:
        parts = [imp.check_ratios(val.head, val.hands, regime_visibility(r, val, seed=1))
                 for r in regimes]
    finally:
        imp.blend = kept
    ratio_m = np.concatenate([p[0] for p in parts])
    ratio_i = np.concatenate([p[1] for p in parts])
    if ratio_m.size == 0:
        raise ValueError("no hidden runs in val to fit the observation check's ratios on")
    return float(ratio_m.mean()), float(ratio_i.mean())


def check_report(imp: HandTrajectoryImputer, val, blend: InterpolationBlend,
                 regimes: tuple[str, ...]) -> dict:
    """Val invisible-frame error by regime of the blend without and with its observation check
    (the same seed as the fit)."""
    plain = InterpolationBlend(blend.variance_m2, blend.strength, blend.speed_edges_m,
                               interpolant=blend.interpolant)
    out: dict[str, dict[str, float]] = {"without_check_cm": {}, "with_check_cm": {}}
    kept = imp.blend
    try:
        for r in regimes:
            vis = regime_visibility(r, val, seed=1)
            for key, b in (("without_check_cm", plain), ("with_check_cm", blend)):
                imp.blend = b
                mean = run_imputer(imp, val.head, val.hands, vis).mean
                out[key][r] = float(position_error_cm(mean[..., POS], val.hands[..., POS])
                                    [~vis].mean())
    finally:
        imp.blend = kept
    return {"check_prior_runs": blend.check_prior_runs,
            "check_expected_ratio": list(blend.check_expected_ratio),
            "check_parities": blend.check_parities,
            "check_interpolation": blend.check_interpolation, **out}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Fit the imputer's interpolation blend on val.")
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--regimes", nargs="+", default=list(REGIMES), choices=REGIMES)
    add_window_arguments(p)
    p.add_argument("--speed-edges", type=float, nargs="*", default=list(SPEED_EDGES_M),
                   help="hand speed bucket edges, m per frame (none: gap geometry only)")
    p.add_argument("--observation-check", type=float, default=None, metavar="RUNS",
                   help="give the blend the observation check with this many pseudo-runs")
    p.add_argument("--check-parities", type=int, default=1, choices=(1, 2),
                   help="with --observation-check: 2 hides the odd-numbered runs too, beside "
                        "the even-numbered ones (one more batch row where a hand was seen twice)")
    p.add_argument("--interpolant", choices=INTERPOLANTS, default=None,
                   help="what the model is blended with: linear interpolation of world "
                        "positions, or of the hands relative to the head (default: the model's "
                        "own prior; not with --check-only)")
    p.add_argument("--check-model-only", action="store_true",
                   help="with --observation-check: rescale only the network's variance "
                        "(interpolation's factor stays 1)")
    p.add_argument("--check-only", action="store_true",
                   help="keep the model's fitted blend and only add --observation-check to it")
    p.add_argument("--write", action="store_true", help="store the blend in the model's JSON")
    args = p.parse_args(argv)
    imp = HandTrajectoryImputer.from_directory(args.model)
    val = load_subset("val", imp, args)
    if args.check_only:
        if imp.blend is None:
            raise SystemExit(f"{args.model} has no interpolation blend to add the check to")
        blend, report = imp.blend, dict(json.loads((args.model / JSON_NAME).read_text())
                                        ["interpolation_blend_fit"])
    else:
        blend, report = fit_blend(imp, val, tuple(args.regimes),
                                  speed_edges=tuple(args.speed_edges),
                                  interpolant=args.interpolant or imp.prior_kind)
    if blend is not None and args.observation_check is not None:
        blend = InterpolationBlend(blend.variance_m2, blend.strength, blend.speed_edges_m,
                                   args.observation_check, check_parities=args.check_parities,
                                   interpolant=blend.interpolant,
                                   check_interpolation=not args.check_model_only)
        expected = fit_check_expected_ratio(imp, val, blend, tuple(args.regimes))
        blend = InterpolationBlend(blend.variance_m2, blend.strength, blend.speed_edges_m,
                                   args.observation_check, expected, args.check_parities,
                                   blend.interpolant, not args.check_model_only)
        print(f"observation check: mean run ratio on val, model {expected[0]:.3f}, "
              f"interpolation {expected[1]:.3f}")
        report["observation_check"] = check_report(imp, val, blend, tuple(args.regimes))
        for key, by in report["observation_check"].items():
            if isinstance(by, dict):
                print(f"{key}: " + "  ".join(f"{r} {e:.2f}" for r, e in by.items()))
    for g in report["grid"]:
        print(f"k {g['strength']:7.2f}: {g['pooled_cm']:.3f} cm  " + "  ".join(
            f"{r} {e:.2f}" for r, e in g["by_regime_cm"].items()))
    print(f"without blend: {report['without_blend_cm']:.3f} cm; chosen k: "
          f"{report['chosen_strength']} ({report['chosen_cm']:.3f} cm)")
    if args.write:
        jp = args.model / JSON_NAME
        meta = json.loads(jp.read_text())
        meta["interpolation_blend"] = None if blend is None else blend.to_dict()
        meta["interpolation_blend_fit"] = report
        jp.write_text(json.dumps(meta, indent=1) + "\n")
        print(f"wrote interpolation_blend into {jp}")
    print(json.dumps({k: report[k] for k in ("without_blend_cm", "chosen_strength",
                                             "chosen_cm")}))


if __name__ == "__main__":
    main()
