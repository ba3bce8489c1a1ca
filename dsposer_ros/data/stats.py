"""Figures about the motion data: visibility of the hands vs the paper's Table 8, axis checks.

    python -m dsposer_ros.data.stats [--cone-deg 90] [--output FILE.md] [--cache-dir DIR]

Writes a Markdown report (and FILE.json next to it) and prints it. Default output:
<cache>/stats/bandai-stats.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dsposer_ros import skeleton as sk
from dsposer_ros.data import windows
from dsposer_ros.data.bandai import Corpus, cache_root
from dsposer_ros.geometry import normalize, quat_to_matrix
from dsposer_ros.signals.tracking import facing_direction
from dsposer_ros.signals.visibility import FovConfig, hands_visible, visibility_counts

# DSPoser (NeurIPS 2024) Table 8: share of frames with 0 / 1 / 2 hands visible (90 deg FoV).
PAPER_TABLE8 = {"AMASS": (0.828, 0.120, 0.052), "Ego-Exo4D": (0.730, 0.194, 0.076)}


def _frames(c: Corpus, takes: list[int]) -> np.ndarray:
    return np.concatenate(
        [np.arange(c.take_start[k], c.take_start[k] + c.take_len[k]) for k in takes]
    )


def split_statistics(
    split: str, cone_deg: float = 90.0, cache_dir: str | Path | None = None
) -> dict[str, object]:
    """Takes, frames, visibility shares and axis checks of one split ('all' for everything)."""
    c = windows.get_corpus(cache_dir)
    takes = windows._takes_in(c, split)
    fr = _frames(c, takes)
    a = windows.hmd_alignment(cache_dir)
    joints = c.joints[fr].astype(np.float64)
    hmd = quat_to_matrix(c.quats[fr, sk.HEAD]) @ a
    head = joints[:, sk.HEAD]
    wrists = joints[:, list(sk.WRISTS)]
    vis = hands_visible(head, hmd, wrists, FovConfig(cone_deg=cone_deg))
    facing = facing_direction(joints)
    fwd = normalize(hmd[:, :2, 0])
    yaw_err = np.degrees(np.arccos(np.clip(np.sum(fwd * normalize(facing[:, :2]), -1), -1, 1)))
    pitch = np.degrees(np.arcsin(np.clip(hmd[:, 2, 0], -1, 1)))
    return {
        "split": split,
        "takes": len(takes),
        "frames": len(fr),
        "visible_0_1_2": [float(v) for v in visibility_counts(vis)],
        "left_visible": float(vis[:, 0].mean()),
        "right_visible": float(vis[:, 1].mean()),
        "head_above_pelvis_share": float(np.mean(head[:, 2] > joints[:, sk.PELVIS, 2])),
        "head_height_m_median": float(np.median(head[:, 2])),
        "hmd_forward_vs_facing_yaw_deg_median": float(np.median(yaw_err)),
        "hmd_forward_pitch_deg_median": float(np.median(pitch)),
    }


def walk_direction_check(cache_dir: str | Path | None = None) -> dict[str, float]:
    """For 'walk' takes: angle between the pelvis's net displacement and the mean facing."""
    c = windows.get_corpus(cache_dir)
    angles, along_x = [], []
    for k in np.flatnonzero(c.content == "walk"):
        sl = c.take_slice(int(k))
        disp = c.joints[sl.stop - 1, sk.PELVIS, :2] - c.joints[sl.start, sk.PELVIS, :2]
        face = normalize(facing_direction(c.joints[sl].astype(np.float64))[:, :2].mean(0))
        angles.append(np.degrees(np.arccos(np.clip(normalize(disp) @ face, -1, 1))))
        along_x.append(float(normalize(disp)[0]))
    return {
        "walk_takes": len(angles),
        "displacement_vs_facing_deg_median": float(np.median(angles)),
        "displacement_vs_facing_deg_p95": float(np.percentile(angles, 95)),
        "share_walking_along_plus_x": float(np.mean(np.asarray(along_x) > 0.7)),
    }


def report(cone_deg: float = 90.0, cache_dir: str | Path | None = None) -> dict[str, object]:
    a = windows.hmd_alignment(cache_dir)
    return {
        "cone_deg": cone_deg,
        "hmd_alignment_columns_xyz_in_head_joint_frame": a.round(4).tolist(),
        "splits": [split_statistics(s, cone_deg, cache_dir) for s in (*windows.SPLITS, "all")],
        "walk": walk_direction_check(cache_dir),
        "paper_table8": PAPER_TABLE8,
    }


def to_markdown(r: dict[str, object]) -> str:
    lines = [
        f"Hands visible per frame, {r['cone_deg']:g} deg full-cone FoV (share of frames)",
        "",
        "| data | takes | frames | 0 hands | 1 hand | 2 hands |",
        "|---|---|---|---|---|---|",
    ]
    for s in r["splits"]:  # type: ignore[attr-defined]
        v = s["visible_0_1_2"]
        lines.append(
            f"| Bandai {s['split']} | {s['takes']} | {s['frames']} | {100 * v[0]:.1f} % | "
            f"{100 * v[1]:.1f} % | {100 * v[2]:.1f} % |"
        )
    for name, v in PAPER_TABLE8.items():
        lines.append(
            f"| {name} (paper Table 8) | | | {100 * v[0]:.1f} % | {100 * v[1]:.1f} % | "
            f"{100 * v[2]:.1f} % |"
        )
    lines += ["", "Checks (all frames):", "```", json.dumps(r["splits"][-1], indent=1), "```"]  # type: ignore[index]
    lines += ["Walk takes:", "```", json.dumps(r["walk"], indent=1), "```"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cone-deg", type=float, default=90.0, help="full cone angle (default 90)")
    p.add_argument("--output", type=Path, default=None, help="Markdown file to write")
    p.add_argument("--cache-dir", type=Path, default=None)
    args = p.parse_args(argv)
    r = report(args.cone_deg, args.cache_dir)
    out = args.output or cache_root(args.cache_dir) / "stats" / "bandai-stats.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = to_markdown(r)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps(r, indent=1))
    print(text)
    print(f"written: {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
