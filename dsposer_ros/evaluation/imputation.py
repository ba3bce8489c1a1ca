"""Evaluate the hand imputer against interpolation baselines, with calibration and a figure.

    python -m dsposer_ros.evaluation.imputation --model models/hand_imputer --split test --out DIR

Reports hand position error (cm) on invisible frames for the MAE ensemble mean, linear
interpolation between the nearest visible frames (hold at the ends), hold-last-value, and a
head-relative mean (mean hand offset in the head's yaw frame, fitted on the validation split).
Interpolation and hold need a visible frame of that hand in the window; where there is none they
fall back to the head-relative mean (both groups are reported). Calibration: share of invisible
position coordinates within +-1 and +-2 sigma for aleatoric, epistemic and total variance, raw and,
with --fit-scale-on val, after one variance scale fitted on that split (never on the test split).
Writes DIR/metrics.json, DIR/metrics.md and DIR/imputation_uncertainty.png (cf. DSPoser Fig. 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.metrics import (
    gaussian_nll,
    hold_last_value,
    linear_interpolation,
    mean_error_cm,
    sigma_coverage,
    variance_scale_for_coverage,
)
from dsposer_ros.inference.hand_window import HEAD_POSITION, HEAD_ROT6D
from dsposer_ros.inference.imputer import HandTrajectoryImputer, ImputedHands

POS = slice(0, 3)


def load_split(split: str, imp: HandTrajectoryImputer, args: argparse.Namespace
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if args.data == "synthetic":
        from dsposer_ros.training.synthetic import make_windows  # numpy-only helper

        w = make_windows(args.synthetic_n, imp.window, imp.hand_dimensions,
                         seed={"val": 1}.get(split, 2))
        return w.head, w.hands, w.visible
    from dsposer_ros.data.windows import load_windows

    w = load_windows(split, window=imp.window, stride=args.stride,
                     hand_repr=imp.hand_representation, cache_dir=args.cache_dir)
    head, hands, vis = np.asarray(w.head), np.asarray(w.hands), np.asarray(w.visible, bool)
    if args.max_windows and head.shape[0] > args.max_windows:
        sel = np.random.default_rng(0).choice(head.shape[0], args.max_windows, replace=False)
        sel.sort()
        head, hands, vis = head[sel], hands[sel], vis[sel]
    return head, hands, vis


def run_imputer(imp: HandTrajectoryImputer, head: np.ndarray, hands: np.ndarray,
                vis: np.ndarray, batch: int = 256) -> ImputedHands:
    parts = [imp.impute_batch(head[i:i + batch], hands[i:i + batch], vis[i:i + batch])
             for i in range(0, head.shape[0], batch)]
    return ImputedHands(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                          ("mean", "aleatoric", "epistemic", "observed")))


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


def calibration(out: ImputedHands, truth: np.ndarray, where: np.ndarray, scale: float
                ) -> dict[str, float]:
    res = {}
    for name, var in (("aleatoric", out.aleatoric), ("epistemic", out.epistemic),
                      ("total", out.total)):
        v = scale * var[..., POS]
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


def evaluate(imp: HandTrajectoryImputer, args: argparse.Namespace) -> dict:
    imp.variance_scale = 1.0  # raw variances; a fitted scale is applied explicitly below
    fa = imp.canon.forward_axis
    val_head, val_hands, val_vis = load_split("val", imp, args)
    offsets = fit_head_relative_offsets(val_head, val_hands, fa)
    scale, scale_info = 1.0, "none (raw variances)"
    if args.fit_scale_on:
        fit_out = run_imputer(imp, val_head, val_hands, val_vis)
        inv = ~val_vis
        scale = variance_scale_for_coverage(fit_out.mean[..., POS], val_hands[..., POS],
                                            fit_out.total[..., POS], inv)
        scale_info = f"fitted on {args.fit_scale_on} (total variance, ±2σ -> 95.4%)"
    del val_head, val_hands, val_vis

    head, hands, vis = load_split(args.split, imp, args)
    out = run_imputer(imp, head, hands, vis)
    truth = hands[..., POS]
    inv = ~vis  # (N, T, 2)
    head_rel = head_relative_baseline(head, offsets, fa)
    lin, hold, anchored = interpolation_baselines(hands, vis, head_rel)
    inv_anch = inv & anchored[:, None, :]
    methods = {"mae_ensemble": out.mean[..., POS], "linear_interpolation": lin,
               "hold_last_value": hold, "head_relative_mean": head_rel}
    errors = {}
    for group, where in (("invisible_all", inv), ("invisible_anchored", inv_anch),
                         ("visible", vis)):
        errors[group] = {k: mean_error_cm(v, truth, where) for k, v in methods.items()}
    cal_raw = calibration(out, truth, inv, 1.0)
    cal_scaled = calibration(out, truth, inv, scale) if args.fit_scale_on else None
    ratio = {g: errors[g]["mae_ensemble"] / errors[g]["linear_interpolation"]
             for g in ("invisible_all", "invisible_anchored")}
    metrics = {
        "split": args.split, "windows": int(head.shape[0]), "model": str(args.model),
        "hand_representation": imp.hand_representation, "ensemble_size": imp.ensemble_size,
        "frames": {"invisible": int(inv.sum()), "invisible_anchored": int(inv_anch.sum()),
                   "visible": int(vis.sum()), "visible_share": float(vis.mean())},
        "position_error_cm": errors, "mae_over_linear": ratio,
        "calibration_raw": cal_raw, "variance_scale": scale, "variance_scale_source": scale_info,
        "calibration_scaled": cal_scaled,
        "head_relative_offsets_m": offsets.tolist(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    n_fig = pick_figure_window(vis)
    plot_window(args.out / "imputation_uncertainty.png", out, truth, vis, n_fig)
    metrics["figure_window"] = n_fig
    return metrics


def to_markdown(m: dict) -> str:
    e = m["position_error_cm"]
    lines = [f"# Hand imputation, split `{m['split']}` ({m['windows']} windows, "
             f"{m['ensemble_size']} members, {m['hand_representation']})", "",
             f"Hand frames visible: {100 * m['frames']['visible_share']:.1f}%. "
             f"Invisible frames: {m['frames']['invisible']} (with a visible frame of that hand "
             f"in the window: {m['frames']['invisible_anchored']}).", "",
             "| position error (cm) | " + " | ".join(e) + " |",
             "|---|" + "---|" * len(e)]
    for k in e["invisible_all"]:
        lines.append(f"| {k} | " + " | ".join(f"{e[g][k]:.2f}" for g in e) + " |")
    r = m["mae_over_linear"]
    lines += ["", f"MAE / linear interpolation: {r['invisible_all']:.3f} (all invisible), "
              f"{r['invisible_anchored']:.3f} (anchored invisible).", "",
              "| calibration (invisible position coords) | ±1σ | ±2σ | NLL |", "|---|---|---|---|"]
    for label, cal in (("raw", m["calibration_raw"]), ("scaled", m["calibration_scaled"])):
        if cal is None:
            continue
        for u in ("aleatoric", "epistemic", "total"):
            lines.append(f"| {u} ({label}) | {100 * cal[f'{u}_within_1sigma']:.1f}% | "
                         f"{100 * cal[f'{u}_within_2sigma']:.1f}% | {cal[f'{u}_nll']:.3f} |")
    lines += ["", f"Variance scale: {m['variance_scale']:.3f} ({m['variance_scale_source']}).",
              ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Evaluate the hand imputer (errors, calibration).")
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--split", default="test")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-n", type=int, default=256)
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--max-windows", type=int, default=0, help="subsample (0 = all)")
    p.add_argument("--fit-scale-on", choices=["val"], default=None,
                   help="fit one variance scale on this split (never the test split)")
    p.add_argument("--write-scale", action="store_true",
                   help="store the fitted scale as variance_scale in the model's JSON")
    args = p.parse_args(argv)
    imp = HandTrajectoryImputer.from_directory(args.model)
    metrics = evaluate(imp, args)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=1) + "\n")
    md = to_markdown(metrics)
    (args.out / "metrics.md").write_text(md)
    print(md)
    if args.write_scale and args.fit_scale_on:
        jp = args.model / "hand_imputer.json"
        meta = json.loads(jp.read_text())
        meta["variance_scale"] = metrics["variance_scale"]
        meta["variance_scale_source"] = metrics["variance_scale_source"]
        jp.write_text(json.dumps(meta, indent=1) + "\n")
        print(f"wrote variance_scale {metrics['variance_scale']:.4f} into {jp}")


if __name__ == "__main__":
    main()
