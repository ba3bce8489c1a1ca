"""The body stream a replay produced, against the bag's ground truth: metrics, a PNG and a GIF.

Reads /body/pose (the body generator's output, one per head pose) and /ground_truth/body from a
bag recorded by `dsposer demo`; frames are matched by stamp (every output carries the stamp of the
head pose it answers). Metrics over the matched frames: MPJPE, hand / upper / lower body position
error, MPJVE over consecutive frames, jitter of the published stream and of the ground truth, and
the mean spread the generator reported (position_std). The latency the body generator measured
(/diagnostics, "latency (ms) /body/pose") is taken from the last status in the bag.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.bags.io import BagReader

CM = 100.0


def _stamp(t: object) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)  # type: ignore[attr-defined]


def _named_joints(msg: object) -> dict[str, np.ndarray]:
    poses = msg.poses  # type: ignore[attr-defined]
    return {n: np.array([p.position.x, p.position.y, p.position.z])
            for n, p in zip(msg.joint_names, poses, strict=False)}  # type: ignore[attr-defined]  # fmt: skip


def read_bodies(bag_path: Path) -> dict:
    """Matched frames. The ground truth may be another skeleton (Ego-Exo4D's COCO-17): then the
    joints the two share by name are scored (12 for COCO-17), a joint a frame lacks as NaN."""
    pred: dict[int, tuple[np.ndarray, float]] = {}
    truth: dict[int, dict[str, np.ndarray]] = {}
    latency = ""
    with BagReader(bag_path) as bag:
        for m, msg in bag.decoded(["/body/pose", "/ground_truth/body", "/diagnostics"]):
            if m.topic == "/diagnostics":
                for status in msg.status:
                    for kv in status.values:
                        # the newest figure (a quiet last window reports "-")
                        if kv.key == "latency (ms) /body/pose" and kv.value.startswith("p50"):
                            latency = kv.value
                continue
            joints = _named_joints(msg)
            if m.topic == "/body/pose":
                if not all(n in joints for n in skeleton.JOINT_NAMES):
                    continue
                std = float(np.mean(msg.position_std)) if len(msg.position_std) else 0.0
                pred[_stamp(msg.header.stamp)] = (
                    np.stack([joints[n] for n in skeleton.JOINT_NAMES]), std)
            else:
                truth[_stamp(msg.header.stamp)] = joints
    named = set().union(*truth.values()) if truth else set()
    scored = [n for n in skeleton.JOINT_NAMES if n in named]
    index = [skeleton.JOINT_INDEX[n] for n in scored]
    stamps = np.array(sorted(set(pred) & set(truth)), dtype=np.int64)
    nan = np.full(3, np.nan)
    full = np.stack([pred[s][0] for s in stamps]) if len(stamps) else np.zeros((0, 22, 3))
    return {
        "stamps_ns": stamps,
        "pred_full": full,
        "pred": full[:, index],
        "truth": np.array([[truth[s].get(n, nan) for n in scored] for s in stamps]).reshape(
            len(stamps), len(scored), 3),
        "joint_names": scored,
        "std_m": np.array([pred[s][1] for s in stamps]),
        "bodies": len(pred),
        "truth_frames": len(truth),
        "latency_ms": latency,
    }


def _runs(stamps: np.ndarray, gap_ns: int = 100_000_000) -> list[slice]:
    """Stretches of consecutive frames (a take gap or a missing body ends one)."""
    cuts = np.flatnonzero(np.diff(stamps) > gap_ns) + 1
    edges = [0, *cuts.tolist(), len(stamps)]
    return [slice(a, b) for a, b in itertools.pairwise(edges) if b > a]


def _columns(names: list[str], group: tuple[int, ...]) -> list[int]:
    wanted = {skeleton.JOINT_NAMES[i] for i in group}
    return [k for k, n in enumerate(names) if n in wanted]


def body_metrics(r: dict, fps: float = 30.0) -> dict:
    pred, truth = r["pred"], r["truth"]
    names = r.get("joint_names", list(skeleton.JOINT_NAMES))
    out: dict = {
        "bodies_published": r["bodies"],
        "ground_truth_frames": r["truth_frames"],
        "frames_scored": len(pred),
        "latency_ms_p50_p95_max": r["latency_ms"],
        "joints_scored": len(names),
    }
    if len(names) < skeleton.NUM_JOINTS:
        out["joints_scored_names"] = list(names)  # the ground truth's skeleton is another
    if not len(pred) or not names:
        return out
    err = np.linalg.norm(pred - truth, axis=-1) * CM  # (N, J); NaN where the truth lacks a joint
    out["mpjpe_cm"] = float(np.nanmean(err))
    for key, group in (("hand_pe_cm", skeleton.WRISTS), ("upper_pe_cm", skeleton.UPPER_BODY),
                       ("lower_pe_cm", skeleton.LOWER_BODY)):  # fmt: skip
        cols = _columns(names, tuple(group))
        if cols:
            out[key] = float(np.nanmean(err[:, cols]))
    out["mean_position_std_cm"] = float(r["std_m"].mean() * CM)
    vel, jit_p, jit_t = [], [], []
    for run in _runs(r["stamps_ns"]):
        p, t = pred[run], truth[run]
        if len(p) >= 2:
            vel.append(np.linalg.norm(np.diff(p - t, axis=0), axis=-1).ravel() * fps * CM)
        if len(p) >= 4:
            for x, acc in ((p, jit_p), (t, jit_t)):
                third = x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3]
                acc.append(np.linalg.norm(third, axis=-1).ravel() * fps**3 / 100.0)
    if vel:
        out["mpjve_cm_s"] = float(np.nanmean(np.concatenate(vel)))
    if jit_p:
        out["jitter"] = float(np.nanmean(np.concatenate(jit_p)))
        out["jitter_ground_truth"] = float(np.nanmean(np.concatenate(jit_t)))
    return out


def _bones(joints: np.ndarray) -> np.ndarray:
    """(x, y) of every bone as one polyline, NaN between bones: one artist per skeleton."""
    pairs = [(parent, j) for j, parent in enumerate(skeleton.PARENTS) if parent >= 0]
    out = np.full((3 * len(pairs), 2), np.nan)
    for k, (parent, j) in enumerate(pairs):
        out[3 * k], out[3 * k + 1] = joints[parent], joints[j]
    return out


def _truth_points(r: dict, i: int, centre: np.ndarray, axis: int) -> np.ndarray:
    """The ground truth: its bones where it is our skeleton, else the scored joints as points."""
    view = _view(r["truth"][i], centre, axis)
    return _bones(view) if _truth_is_ours(r) else view


def _truth_is_ours(r: dict) -> bool:
    return len(r.get("joint_names", skeleton.JOINT_NAMES)) == skeleton.NUM_JOINTS


def _truth_style(r: dict) -> dict:
    if _truth_is_ours(r):
        return {"color": "black", "lw": 2, "label": "ground truth"}
    return {"color": "black", "ls": "none", "marker": "o", "ms": 4,
            "label": "ground truth (shared joints)"}  # fmt: skip


def _centre(r: dict, i: int) -> np.ndarray:
    """The pelvis the views are drawn around: the ground truth's, where it has one."""
    names = r.get("joint_names", skeleton.JOINT_NAMES)
    if "pelvis" in names and np.all(np.isfinite(r["truth"][i, list(names).index("pelvis")])):
        return r["truth"][i, list(names).index("pelvis")]
    return r.get("pred_full", r["pred"])[i, skeleton.PELVIS]


def _view(joints: np.ndarray, centre: np.ndarray, axis: int) -> np.ndarray:
    """Side (axis 0: x-z) or front (axis 1: y-z) projection around the pelvis."""
    return np.stack([joints[:, axis] - centre[axis], joints[:, 2]], axis=1)


def plot_bodies(r: dict, png: Path, gif: Path | None = None, frames: int = 90) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pred, truth = r.get("pred_full", r["pred"]), r["truth"]
    if not len(pred):
        return
    picks = np.linspace(0, len(pred) - 1, 4).astype(int)
    fig, axes = plt.subplots(2, 5, figsize=(16, 7), gridspec_kw={"width_ratios": [1, 1, 1, 1, 2]})
    for k, i in enumerate(picks):
        for row, axis in enumerate((1, 0)):
            ax = axes[row, k]
            centre = _centre(r, i)
            ax.plot(*_truth_points(r, i, centre, axis).T, **_truth_style(r))
            ax.plot(*_bones(_view(pred[i], centre, axis)).T, color="tab:orange", lw=2,
                    label="generated")  # fmt: skip
            ax.set_aspect("equal")
            ax.set_xlim(-1.0, 1.0)
            ax.set_ylim(-0.05, 2.0)
            ax.set_title(f"t = {(r['stamps_ns'][i] - r['stamps_ns'][0]) / 1e9:.1f} s, "
                         + ("front" if axis == 1 else "side"), fontsize=9)  # fmt: skip
    t = (r["stamps_ns"] - r["stamps_ns"][0]) / 1e9
    err = np.nanmean(np.linalg.norm(r["pred"] - truth, axis=-1), axis=-1) * CM
    ax = axes[0, 4]
    ax.plot(t, err, color="tab:orange", lw=1)
    ax.set_ylabel("MPJPE (cm)")
    ax.set_title("per-frame joint error")
    ax = axes[1, 4]
    ax.plot(t, r["std_m"] * CM, color="tab:purple", lw=1)
    ax.set_ylabel("mean position std (cm)")
    ax.set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(png, dpi=100)
    plt.close(fig)
    if gif is not None:
        _animate(r, gif, frames)


def _animate(r: dict, gif: Path, frames: int) -> None:
    """Front and side views frame by frame. The axes are drawn once and only the skeletons
    and the clock are redrawn on them (blitting): a full redraw per frame took ~0.5 s, most
    of it tick labels, and made the demo's report the slowest part of a short replay."""
    import matplotlib.pyplot as plt
    from PIL import Image

    pred = r.get("pred_full", r["pred"])
    picks = np.linspace(0, len(pred) - 1, min(frames, len(pred))).astype(int)
    fig, axes = plt.subplots(1, 2, figsize=(7, 4))
    views = []
    for ax, axis in zip(axes, (1, 0), strict=True):
        ax.set_aspect("equal")
        ax.set_xlim(-1.0, 1.0)
        ax.set_ylim(-0.05, 2.0)
        ax.set_title("front" if axis == 1 else "side", fontsize=9)
        (truth_line,) = ax.plot([], [], animated=True, **_truth_style(r))
        (pred_line,) = ax.plot([], [], color="tab:orange", lw=2, label="generated",
                               animated=True)  # fmt: skip
        clock = ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top", fontsize=8,
                        animated=True)  # fmt: skip
        views.append((ax, axis, truth_line, pred_line, clock))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, frameon=False, fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.canvas.draw()
    backgrounds = [fig.canvas.copy_from_bbox(ax.bbox) for ax in axes]
    images = []
    for i in picks:
        centre = _centre(r, i)
        for (ax, axis, truth_line, pred_line, clock), background in zip(views, backgrounds,
                                                                          strict=True):
            fig.canvas.restore_region(background)
            truth_line.set_data(*_truth_points(r, i, centre, axis).T)
            pred_line.set_data(*_bones(_view(pred[i], centre, axis)).T)
            clock.set_text(f"t = {(r['stamps_ns'][i] - r['stamps_ns'][0]) / 1e9:.1f} s")
            for artist in (truth_line, pred_line, clock):
                ax.draw_artist(artist)
        rgba = np.asarray(fig.canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[..., :3].copy()))
    plt.close(fig)
    images[0].save(gif, save_all=True, append_images=images[1:], duration=100, loop=0)


def summary_markdown(m: dict) -> str:
    if not m.get("frames_scored"):
        return f"\nBody: {m['bodies_published']} bodies published, none matched ground truth.\n"
    keys = ("mpjpe_cm", "hand_pe_cm", "upper_pe_cm", "lower_pe_cm", "mpjve_cm_s", "jitter")
    head = " | ".join(keys)
    cells = " | ".join(f"{m[k]:.2f}" if k in m else "-" for k in keys)
    return (
        f"\n## Body\n\n{m['bodies_published']} bodies published for "
        f"{m['ground_truth_frames']} ground-truth frames; {m['frames_scored']} scored.\n\n"
        f"![body](body.png)\n\n| {head} | jitter (ground truth) | mean σ (cm) |\n"
        f"|{'---|' * (len(keys) + 2)}\n| {cells} | {m.get('jitter_ground_truth', float('nan')):.2f}"
        f" | {m['mean_position_std_cm']:.2f} |\n\n"
        f"Body generator latency (head pose arrival to body publish, ms, p50 / p95 / max): "
        f"{m['latency_ms_p50_p95_max'] or '-'}.\n"
    )
