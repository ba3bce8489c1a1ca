"""Evaluate the hand imputer: per subset and visibility regime, against baselines, calibrated.

    python -m dsposer_ros.evaluation.imputation --model models/hand_imputer --out DIR \
        --fit-scale-on val [--head-regressor models/hand_head_regressor]

The cells (evaluation.generalisation): subsets test-dataset-1, test-dataset-2, heldout,
unseen_content x regimes cone90, camera, random10/35/50/70, each with the invisible-frame error
of the model, linear interpolation, hold-last, the head-relative mean (fitted on the validation
split) and the head-only regressor, the error next to observations, the observed-frame error and
+-1/2 sigma coverage. The variance calibration is fitted on the validation split (pooled over the
regimes), never on a test subset: by default by the size of the predicted variance with the
source datasets weighted equally (inference.variance_calibration, `--calibration binned`), or
one pooled scale (`--calibration scale`). The headline of earlier versions (whole test split, 90 deg
cone: `position_error_cm`, `calibration_*`, `mae_over_linear`) is kept in the same keys.
Writes DIR/metrics.json, DIR/metrics.md and DIR/imputation_uncertainty.png (cf. DSPoser Fig. 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.generalisation import (
    REGIMES,
    SUBSETS,
    Baselines,
    EvalWindows,
    evaluate_cell,
    fit_variance_calibration,
    fit_variance_scale,
    regime_visibility,
    run_imputer,
    windows_from_features,
)
from dsposer_ros.evaluation.metrics import (
    gaussian_nll,
    hold_last_value,
    linear_interpolation,
    mean_error_cm,
    sigma_coverage,
)
from dsposer_ros.inference.hand_window import HEAD_POSITION, HEAD_ROT6D
from dsposer_ros.inference.imputer import HandTrajectoryImputer, ImputedHands
from dsposer_ros.inference.variance_calibration import VarianceCalibration, scale_factor

POS = slice(0, 3)


def _head_yaw_frames(head: np.ndarray, forward_axis: int) -> np.ndarray:
    col = head[..., HEAD_ROT6D][..., 3 * forward_axis: 3 * forward_axis + 3]
    return np.arctan2(col[..., 1], col[..., 0])  # (N, T)


def fit_head_relative_offsets(head: np.ndarray, hands: np.ndarray, forward_axis: int
                              ) -> np.ndarray:
    """Mean hand offset from the head per hand, in the head's yaw frame: (2, 3) metres."""
    yaw = _head_yaw_frames(head, forward_axis)[..., None]  # (N, T, 1)
    d = hands[..., POS] - head[..., None, HEAD_POSITION]  # (N, T, 2, 3)
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]],
                     -1)
    return local.reshape(-1, 2, 3).mean(0)


def head_relative_baseline(head: np.ndarray, offsets: np.ndarray, forward_axis: int
                           ) -> np.ndarray:
    """Hand positions (N, T, 2, 3) = head position + yaw-rotated mean offset."""
    yaw = _head_yaw_frames(head, forward_axis)[..., None]  # (N, T, 1)
    c, s = np.cos(yaw), np.sin(yaw)
    o = offsets[None, None]  # (1, 1, 2, 3)
    world = np.stack([c * o[..., 0] - s * o[..., 1], s * o[..., 0] + c * o[..., 1],
                      o[..., 2] + 0.0 * c], -1)
    return world + head[..., None, HEAD_POSITION]


def interpolation_baselines(hands: np.ndarray, vis: np.ndarray, fallback: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear and hold baselines (N, T, 2, 3) + mask (N, 2) of hands with a visible frame."""
    lin, hold = fallback.copy(), fallback.copy()
    anchored = vis.any(1)  # (N, 2)
    for n, h in zip(*np.nonzero(anchored), strict=True):
        lin[n, :, h] = linear_interpolation(hands[n, :, h, POS], vis[n, :, h])
        hold[n, :, h] = hold_last_value(hands[n, :, h, POS], vis[n, :, h])
    return lin, hold, anchored


def calibration(out: ImputedHands, truth: np.ndarray, where: np.ndarray,
                scale: float | VarianceCalibration) -> dict[str, float]:
    res = {}
    factor = scale_factor(scale, out.total)
    for name, var in (("aleatoric", out.aleatoric), ("epistemic", out.epistemic),
                      ("total", out.total)):
        v = factor * var[..., POS]
        for k in (1, 2):
            res[f"{name}_within_{k}sigma"] = sigma_coverage(out.mean[..., POS], truth, v, k, where)
        res[f"{name}_nll"] = gaussian_nll(out.mean[..., POS], truth, v, where)
    return res


def plot_window(path: Path, out: ImputedHands, truth: np.ndarray, vis: np.ndarray, n: int,
                hand: int = 1) -> None:
    """Fig. 3-like plot: each position coordinate of one hand over one window."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(truth.shape[1])
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for c, ax in enumerate(axes):
        mu = out.mean[n, :, hand, c]
        sd = np.sqrt(out.total[n, :, hand, c])
        ax.fill_between(t, mu - 2 * sd, mu + 2 * sd, color="tab:blue", alpha=0.15,
                        label="±2σ (total, unscaled)")
        ax.fill_between(t, mu - sd, mu + sd, color="tab:blue", alpha=0.3,
                        label="±1σ (total, unscaled)")
        ax.plot(t, mu, color="tab:blue", label="ensemble mean")
        ax.plot(t, truth[n, :, hand, c], "k--", label="ground truth")
        for i in np.nonzero(~vis[n, :, hand])[0]:
            ax.axvspan(i - 0.5, i + 0.5, color="0.85", lw=0, zorder=0)
        ax.set_ylabel(f"{'xyz'[c]} (m)")
    axes[0].set_title(f"{'left' if hand == 0 else 'right'} hand, window {n} "
                      "(grey: hand invisible)")
    axes[-1].set_xlabel("frame (30 fps)")
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pick_figure_window(vis: np.ndarray, hand: int = 1) -> int:
    """First window where the hand is visible in 15-50% of frames (else the most mixed one)."""
    share = vis[:, :, hand].mean(1)
    ok = np.nonzero((share >= 0.15) & (share <= 0.5))[0]
    return int(ok[0]) if ok.size else int(np.argmin(np.abs(share - 0.3)))


def add_window_arguments(p: argparse.ArgumentParser) -> None:
    """The options load_subset reads (the data source and how windows are cut)."""
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-n", type=int, default=256)
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--max-windows", type=int, default=0, help="subsample each subset (0 = all)")


def load_subset(name: str, imp: HandTrajectoryImputer, args: argparse.Namespace
                ) -> EvalWindows:
    """Windows of a subset (a split, or test-dataset-N: the test split of dataset N)."""
    if args.data == "synthetic":
        from dsposer_ros.training.synthetic import make_windows  # numpy-only helper

        seed = {"val": 1}.get(name, 2 + sum(map(ord, name)) % 100)
        w = make_windows(args.synthetic_n, imp.window, imp.hand_dimensions, seed=seed)
        return windows_from_features(w.head, w.hands)
    from dsposer_ros.data.windows import load_windows

    split, _, dataset = name.partition("-")
    w = load_windows(split, window=imp.window, stride=args.stride,
                     hand_repr=imp.hand_representation, cache_dir=args.cache_dir)
    take = np.asarray(w.take).astype(str)
    out = EvalWindows(np.asarray(w.head, np.float64), np.asarray(w.hands, np.float64),
                      np.asarray(w.head_pose, np.float64), take)
    if dataset:
        out = out.select(np.char.startswith(take, dataset + "_"))
    if args.max_windows and len(out) > args.max_windows:
        sel = np.sort(np.random.default_rng(0).choice(len(out), args.max_windows, replace=False))
        out = out.select(sel)
    return out


def legacy_headline(imp: HandTrajectoryImputer, base: Baselines, w: EvalWindows,
                    scale: float | VarianceCalibration
                    ) -> tuple[dict, ImputedHands, np.ndarray]:
    """The earlier versions' headline: whole split, 90 deg cone, same keys."""
    vis = regime_visibility("cone90", w)
    out = run_imputer(imp, w.head, w.hands, vis)
    truth = w.hands[..., POS]
    inv = ~vis
    preds = base.predict(w, vis)
    methods = {"mae_ensemble": out.mean[..., POS], **{k: preds[k] for k in (
        "linear_interpolation", "hold_last_value", "head_relative_mean")}}
    inv_anch = inv & vis.any(1)[:, None, :]
    errors = {g: {k: mean_error_cm(v, truth, where) for k, v in methods.items()}
              for g, where in (("invisible_all", inv), ("invisible_anchored", inv_anch),
                               ("visible", vis))}
    head = {
        "windows": len(w),
        "frames": {"invisible": int(inv.sum()), "invisible_anchored": int(inv_anch.sum()),
                   "visible": int(vis.sum()), "visible_share": float(vis.mean())},
        "position_error_cm": errors,
        "mae_over_linear": {g: errors[g]["mae_ensemble"] / errors[g]["linear_interpolation"]
                            for g in ("invisible_all", "invisible_anchored")},
        "calibration_raw": calibration(out, truth, inv, 1.0),
        "calibration_scaled": calibration(out, truth, inv, scale),
    }
    return head, out, vis


def evaluate(imp: HandTrajectoryImputer, args: argparse.Namespace) -> dict:
    # raw variances; a fitted scale or calibration is applied explicitly below
    imp.variance_scale, imp.calibration = 1.0, None
    head_only = None
    if args.head_regressor and (args.head_regressor / "head_regressor.onnx").exists():
        from dsposer_ros.inference.head_regressor import HeadOnlyRegressor

        head_only = HeadOnlyRegressor.from_directory(args.head_regressor)
    val = load_subset("val", imp, args)
    base = Baselines.fit(val, imp.canon.forward_axis, head_only)
    scale, scale_info = 1.0, "none (raw variances)"
    cal, cal_fit = None, None
    if args.fit_scale_on:
        scale_info = (f"fitted on {args.fit_scale_on} (total variance, ±2σ -> 95.4%, pooled "
                      f"over {', '.join(args.regimes)})")
        if args.calibration == "binned":  # one pass over val gives the single scale too
            cal, cal_fit = fit_variance_calibration(imp, val, tuple(args.regimes))
            scale = cal_fit["single_scale"]
            cal_fit["source"] = (f"fitted on {args.fit_scale_on}, pooled over "
                                 f"{', '.join(args.regimes)}")
            print(calibration_fit_markdown(cal, cal_fit), flush=True)
        else:
            scale = fit_variance_scale(imp, val, tuple(args.regimes))
    applied = cal or scale
    del val
    cells = []
    for name in args.subsets:
        w = load_subset(name, imp, args)
        for regime in args.regimes:
            cell = evaluate_cell(imp, base, w, regime_visibility(regime, w), applied)
            cells.append({"subset": name, "regime": regime, **cell})
            print(f"{name:16s} {regime:9s} model {cell['invisible_cm']['model']:6.2f} cm, "
                  f"linear {cell['invisible_cm']['linear_interpolation']:6.2f}, "
                  f"±2σ {100 * cell['coverage_2sigma']:.1f}%", flush=True)
    w = load_subset(args.split, imp, args)
    headline, out, vis = legacy_headline(imp, base, w, applied)
    metrics = {
        "split": args.split, "model": str(args.model),
        "hand_representation": imp.hand_representation, "ensemble_size": imp.ensemble_size,
        **headline, "variance_scale": scale, "variance_scale_source": scale_info,
        "variance_calibration": cal.to_dict() if cal else None,
        "variance_calibration_fit": cal_fit,
        "head_relative_offsets_m": base.head_relative_offsets.tolist(),
        "head_only_regressor": str(args.head_regressor) if head_only else None,
        "head_regressor_blend": imp.head_blend is not None,
        "cells": cells,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    n_fig = pick_figure_window(vis)
    plot_window(args.out / "imputation_uncertainty.png", out, w.hands[..., POS], vis, n_fig)
    metrics["figure_window"] = n_fig
    return metrics


def _f(x: float, pct: bool = False) -> str:
    return "-" if x != x else f"{100 * x:.1f}%" if pct else f"{x:.2f}"


def cells_markdown(cells: list[dict]) -> list[str]:
    # the blends' columns, where the model has them: the network alone, without the
    # observation check, without the head blend
    extras = [(k, label) for k, label in (("model_without_blend", "w/o blend"),
                                          ("model_without_check", "w/o check"),
                                          ("model_without_head_blend", "w/o head blend"))
              if any(k in c["invisible_cm"] for c in cells)]
    head = "".join(f" {label} |" for _, label in extras)
    lines = ["| subset | regime | visible | model |" + head + " linear | hold | head-rel. | "
             "head-rel. interp. | head-only | model / best | near obs.: model / linear / "
             "head-rel. interp. | observed p50 / p99 / max | ±1σ | ±2σ |",
             "|---|---|---|---|" + "---|" * (10 + len(extras))]
    for c in cells:
        e, n, o = c["invisible_cm"], c["near_observation_cm"], c["observed_cm"]
        raw = "".join(f" {_f(e.get(k, float('nan')))} |" for k, _ in extras)
        lines.append(
            f"| {c['subset']} | {c['regime']} | {_f(c['visible_share'], True)} | "
            f"**{_f(e['model'])}** |{raw} {_f(e['linear_interpolation'])} | "
            f"{_f(e['hold_last_value'])} | {_f(e['head_relative_mean'])} | "
            f"{_f(e.get('head_relative_interpolation', float('nan')))} | "
            f"{_f(e.get('head_only_regressor', float('nan')))} | "
            f"{_f(c['model_over_best_baseline'])} | {_f(n['model'])} / "
            f"{_f(n['linear_interpolation'])} / "
            f"{_f(n.get('head_relative_interpolation', float('nan')))} | "
            f"{_f(o['median'])} / {_f(o['p99'])} / "
            f"{_f(o['max'])} | {_f(c['coverage_1sigma'], True)} | "
            f"{_f(c['coverage_2sigma'], True)} |")
    return lines


def to_markdown(m: dict) -> str:
    e = m["position_error_cm"]
    lines = [f"# Hand imputation ({m['ensemble_size']} members, {m['hand_representation']})", "",
             "Hand position error (cm) on frames the hand was not seen, per subset and "
             "visibility regime. `head-rel. interp.`: linear interpolation of each hand relative "
             "to the head, in the head's yaw frame; `head-only`: a learned regressor of the "
             "hands from the head window alone; `w/o blend`: the network without the "
             "interpolation blend (where the model has one); `w/o check`: the model without "
             "the blend's observation check (where it has one); `w/o head blend`: the model "
             "without the blend with the head-only regressor (where it has one); `model / "
             "best`: the model's error over the best baseline's; "
             "`near obs.`: invisible frames at most 3 frames from an observation; `observed`: "
             "error of the published mean on observed frames; ±kσ: coverage of the total variance "
             "(scaled) on invisible position coordinates.", "", *cells_markdown(m["cells"]), "",
             f"## Whole `{m['split']}` split, 90° cone (the earlier headline)", "",
             f"{m['windows']} windows; hand frames visible: "
             f"{100 * m['frames']['visible_share']:.1f}%. Invisible frames: "
             f"{m['frames']['invisible']} (with a visible frame of that hand in the window: "
             f"{m['frames']['invisible_anchored']}).", "",
             "| position error (cm) | " + " | ".join(e) + " |", "|---|" + "---|" * len(e)]
    for k in e["invisible_all"]:
        lines.append(f"| {k} | " + " | ".join(f"{e[g][k]:.2f}" for g in e) + " |")
    r = m["mae_over_linear"]
    lines += ["", f"Model / linear interpolation: {r['invisible_all']:.3f} (all invisible), "
              f"{r['invisible_anchored']:.3f} (anchored invisible).", "",
              "| calibration (invisible position coords) | ±1σ | ±2σ | NLL |", "|---|---|---|---|"]
    for label, cal in (("raw", m["calibration_raw"]), ("scaled", m["calibration_scaled"])):
        for u in ("aleatoric", "epistemic", "total"):
            lines.append(f"| {u} ({label}) | {100 * cal[f'{u}_within_1sigma']:.1f}% | "
                         f"{100 * cal[f'{u}_within_2sigma']:.1f}% | {cal[f'{u}_nll']:.3f} |")
    lines += ["", f"Variance scale: {m['variance_scale']:.3f} ({m['variance_scale_source']}).",
              ""]
    if m.get("variance_calibration"):
        lines += ["Applied instead of it (the coverage columns above): the calibration by "
                  "predicted variance below.", "",
                  calibration_fit_markdown(VarianceCalibration.from_dict(
                      m["variance_calibration"]), m["variance_calibration_fit"]), ""]
    return "\n".join(lines)


def calibration_fit_markdown(cal: VarianceCalibration, fit: dict) -> str:
    lines = [f"Variance calibration by predicted variance ({fit['bins']} bins, "
             f"{fit['weighting']}; {fit.get('source', '')}): scale "
             + ", ".join(f"{s:.3f} at {100 * np.sqrt(c):.1f} cm" for c, s in
                         zip(cal.centres_m2, cal.scales, strict=True)) + ".", "",
             "| validation, two-fold | ±2σ single scale | ±2σ by predicted variance |",
             "|---|---|---|"]
    for cell, cov in fit["two_fold_coverage_2sigma"].items():
        lines.append(f"| {cell} | {100 * cov['single_scale']:.1f}% | "
                     f"{100 * cov['binned']:.1f}% |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Evaluate the hand imputer (errors, calibration).")
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--split", default="test", help="split of the whole-split headline")
    p.add_argument("--subsets", nargs="+", default=list(SUBSETS))
    p.add_argument("--regimes", nargs="+", default=list(REGIMES), choices=REGIMES)
    p.add_argument("--head-regressor", type=Path, default=Path("models/hand_head_regressor"),
                   help="the head-only baseline's folder (skipped where it is missing)")
    p.add_argument("--out", type=Path, required=True)
    add_window_arguments(p)
    p.add_argument("--fit-scale-on", choices=["val"], default=None,
                   help="fit one variance scale on this split (never a test subset)")
    p.add_argument("--calibration", choices=["scale", "binned"], default="binned",
                   help="with --fit-scale-on: one pooled scale, or a scale by predicted variance "
                        "with the source datasets weighted equally (inference."
                        "variance_calibration; the pooled scale is fitted and stored as well)")
    p.add_argument("--write-scale", action="store_true",
                   help="store the fitted scale as variance_scale (and the calibration as "
                        "variance_calibration, removed with --calibration scale) in the model's "
                        "JSON (with --head-blend: in its head_regressor_blend)")
    p.add_argument("--head-blend", action="store_true",
                   help="evaluate with the model's head-regressor blend (opt-in; "
                        "inference/head_regressor_blend.py)")
    args = p.parse_args(argv)
    imp = HandTrajectoryImputer.from_directory(args.model, head_blend=args.head_blend)
    metrics = evaluate(imp, args)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    md = to_markdown(metrics)
    (args.out / "metrics.md").write_text(md)
    print(md)
    if args.write_scale and args.fit_scale_on:
        jp = args.model / "hand_imputer.json"
        meta = json.loads(jp.read_text())
        target = meta["head_regressor_blend"] if args.head_blend else meta
        target["variance_scale"] = metrics["variance_scale"]
        target["variance_scale_source"] = metrics["variance_scale_source"]
        target.pop("variance_calibration", None)
        if metrics["variance_calibration"]:
            target["variance_calibration"] = metrics["variance_calibration"]
        jp.write_text(json.dumps(meta, indent=1) + "\n")
        print(f"wrote variance_scale {metrics['variance_scale']:.4f}"
              f"{' and variance_calibration' if metrics['variance_calibration'] else ''} "
              f"into {jp}")


if __name__ == "__main__":
    main()
