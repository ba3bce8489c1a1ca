"""What a replay through the graph produced, as a figure, metrics and a summary a person can read.

Reads a bag recorded by `dsposer demo` (ground truth, hand observations, imputed trajectories,
diagnostics). Each frame's imputed value is taken from the newest window that contains it. Errors
are on the frames where the hand was not observed, against linear interpolation and
hold-last-value of the same observation stream.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dsposer_ros.bags.io import BagReader
from dsposer_ros.evaluation.metrics import (
    hold_last_value,
    linear_interpolation,
    mean_error_cm,
    sigma_coverage,
)

HANDS = ("left", "right")


def _stamp(t: object) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)  # type: ignore[attr-defined]


def _position(hand: object) -> np.ndarray:
    p = hand.wrist_pose.position  # type: ignore[attr-defined]
    return np.array([p.x, p.y, p.z])


def read_replay(bag_path: Path) -> dict:
    truth: dict[int, np.ndarray] = {}
    observed: dict[int, np.ndarray] = {}
    imputed: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    diagnostics: dict[str, tuple[int, str]] = {}
    windows = 0
    with BagReader(bag_path) as bag:
        for m, msg in bag.decoded():
            if m.topic == "/ground_truth/hands":
                truth[_stamp(msg.header.stamp)] = np.stack(
                    [_position(msg.left), _position(msg.right)]
                )
            elif m.topic == "/hands/observations":
                observed[_stamp(msg.header.stamp)] = np.array([msg.left.visible, msg.right.visible])
            elif m.topic == "/hands/imputed":
                windows += 1
                t, d = len(msg.stamps), int(msg.hand_dimensions)
                mean = np.asarray(msg.mean, float).reshape(t, 2, d)[..., :3]
                var = (
                    np.asarray(msg.aleatoric_variance, float)
                    + np.asarray(msg.epistemic_variance, float)
                ).reshape(t, 2, d)[..., :3]
                for i, s in enumerate(msg.stamps):
                    imputed[_stamp(s)] = (mean[i], var[i])  # newest window wins
            elif m.topic == "/diagnostics":
                for status in msg.status:
                    level = status.level
                    level = level[0] if isinstance(level, bytes) else int(level)
                    diagnostics[status.name] = (level, status.message)
    stamps = np.array(sorted(truth), dtype=np.int64)
    gt = np.stack([truth[s] for s in stamps]) if len(stamps) else np.zeros((0, 2, 3))
    vis = (
        np.stack([observed.get(s, np.zeros(2, bool)) for s in stamps])
        if len(stamps)
        else (np.zeros((0, 2), bool))
    )
    has = np.array([s in imputed for s in stamps], dtype=bool)
    mean = np.full_like(gt, np.nan)
    var = np.full_like(gt, np.nan)
    for i, s in enumerate(stamps):
        if has[i]:
            mean[i], var[i] = imputed[s]
    return {
        "stamps_ns": stamps,
        "truth": gt,
        "observed": vis,
        "has_imputed": has,
        "mean": mean,
        "variance": var,
        "windows": windows,
        "diagnostics": diagnostics,
        "frames_observed_topic": len(observed),
    }


def replay_metrics(r: dict) -> dict:
    metrics: dict = {
        "frames": len(r["stamps_ns"]),
        "windows_published": r["windows"],
        "frames_with_imputation": int(r["has_imputed"].sum()),
    }
    for h, name in enumerate(HANDS):
        vis = r["observed"][:, h]
        where = r["has_imputed"] & ~vis
        entry: dict = {
            "visible_share": float(vis.mean()) if len(vis) else 0.0,
            "invisible_frames_scored": int(where.sum()),
        }
        if where.any():
            truth, mean, var = r["truth"][:, h], r["mean"][:, h], r["variance"][:, h]
            entry["imputed_error_cm"] = mean_error_cm(mean, truth, where)
            entry["coverage_1sigma"] = sigma_coverage(mean, truth, var, 1.0, where)
            entry["coverage_2sigma"] = sigma_coverage(mean, truth, var, 2.0, where)
            entry["mean_sigma_cm"] = float(100 * np.sqrt(var[where]).mean())
            if vis.any():
                entry["linear_interpolation_error_cm"] = mean_error_cm(
                    linear_interpolation(truth, vis), truth, where
                )
                entry["hold_last_value_error_cm"] = mean_error_cm(
                    hold_last_value(truth, vis), truth, where
                )
        metrics[name] = entry
    metrics["diagnostics"] = {
        k: {"level": v[0], "message": v[1]} for k, v in sorted(r["diagnostics"].items())
    }
    return metrics


def plot_replay(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = (r["stamps_ns"] - r["stamps_ns"][0]) / 1e9 if len(r["stamps_ns"]) else np.zeros(0)
    fig, axes = plt.subplots(3, 2, figsize=(13, 8), sharex=True)
    for h, name in enumerate(HANDS):
        vis = r["observed"][:, h]
        for c, axis_name in enumerate("xyz"):
            ax = axes[c, h]
            _shade(ax, t, ~vis)
            mean, sd = r["mean"][:, h, c], np.sqrt(r["variance"][:, h, c])
            ax.fill_between(
                t, mean - 2 * sd, mean + 2 * sd, color="tab:orange", alpha=0.18, lw=0, label="±2σ"
            )
            ax.fill_between(
                t, mean - sd, mean + sd, color="tab:orange", alpha=0.35, lw=0, label="±1σ"
            )
            ax.plot(t, r["truth"][:, h, c], color="black", lw=1.2, label="ground truth")
            ax.plot(t, mean, color="tab:orange", lw=1.2, label="imputed mean")
            ax.plot(t[vis], r["truth"][vis, h, c], ".", color="tab:green", ms=3, label="observed")
            ax.set_ylabel(f"{name} wrist {axis_name} (m)")
            if c == 0:
                ax.set_title(f"{name} hand (grey: not in view)")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _shade(ax: object, t: np.ndarray, mask: np.ndarray) -> None:
    if not len(t):
        return
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.033
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[start], t[stop - 1] + step, color="0.88", lw=0)  # type: ignore[attr-defined]


def summary_markdown(m: dict, figure: str) -> str:
    lines = [
        "# Replay through the dsposer_ros graph",
        "",
        f"Frames: {m['frames']}, imputed windows: {m['windows_published']}, frames with an "
        f"imputed value: {m['frames_with_imputation']}.",
        "",
        f"![hands]({figure})",
        "",
        "| hand | in view | scored frames (not in view) | imputed error (cm) "
        "| linear interp. (cm) | hold last (cm) | ±1σ | ±2σ | mean σ (cm) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in HANDS:
        e = m[name]

        def f(key: str, pct: bool = False, e: dict = e) -> str:
            v = e.get(key)
            return "-" if v is None else (f"{100 * v:.0f}%" if pct else f"{v:.1f}")

        lines.append(
            f"| {name} | {100 * e['visible_share']:.0f}% "
            f"| {e['invisible_frames_scored']} | "
            f"{f('imputed_error_cm')} | {f('linear_interpolation_error_cm')} | "
            f"{f('hold_last_value_error_cm')} | {f('coverage_1sigma', True)} | "
            f"{f('coverage_2sigma', True)} | {f('mean_sigma_cm')} |"
        )
    lines += ["", "Node status at the end (/diagnostics):", ""]
    names = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
    for node, d in m["diagnostics"].items():
        lines.append(f"- {node}: {names.get(d['level'], d['level'])} ({d['message']})")
    return "\n".join(lines) + "\n"


def write_replay_report(bag_path: Path, out_dir: Path) -> str:
    from dsposer_ros.evaluation.body_replay_report import (
        body_metrics,
        plot_bodies,
        read_bodies,
    )
    from dsposer_ros.evaluation.body_replay_report import summary_markdown as body_summary

    out_dir.mkdir(parents=True, exist_ok=True)
    replay = read_replay(bag_path)
    metrics = replay_metrics(replay)
    plot_replay(replay, out_dir / "hands.png")
    summary = summary_markdown(metrics, "hands.png")
    written = ["hands.png"]
    bodies = read_bodies(bag_path)
    if bodies["bodies"]:
        metrics["body"] = body_metrics(bodies)
        plot_bodies(bodies, out_dir / "body.png", out_dir / "body.gif")
        summary += body_summary(metrics["body"])
        written += ["body.png", "body.gif"]
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out_dir / "summary.md").write_text(summary)
    files = ", ".join([*written, "metrics.json", "summary.md", "recorded/ (bag)"])
    return summary + f"\nWritten: {out_dir}/ {files}\n"
