"""The plain MLP yardstick of issue 10: train for a few minutes, score on the test split.

    python -m dsposer_ros.training.plain_mlp_baseline --minutes 6 [--head-only] --out FILE.json

Issue 10 gives, "for scale", a plain MLP trained for 6 minutes on the 40-frame windows; this is
that recipe, so the figure can be reproduced on the machine at hand (steps per minute differ by
machine and load: the JSON records them). Input: the window's headset positions, rotations and
velocities (and, unless --head-only, the imputed hand positions of the generator windows) in the
canonical frame of its newest frame (origin at the headset, yaw removed); output: every frame's
22 joints relative to that frame's headset position, L1 loss, AdamW, one torch thread. Test
windows (stride 20) get hands from the committed imputer at the 90-degree cone, as evaluate-body's
rows; MPJPE is the mean over takes of the window means (as the table) and per dataset. Not a
product model: nothing is exported.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.geometry import rot6d_to_matrix
from dsposer_ros.inference.hand_prior import head_yaw

HEAD_POS, HEAD_VEL = slice(12, 15), slice(15, 18)


def canonical(head: np.ndarray, hands: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Flat inputs (N, F) and the yaw rotations (N, 3, 3) that took each window to them."""
    yaw = -head_yaw(head)[:, -1]
    rot = np.zeros((len(yaw), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0] = np.cos(yaw), -np.sin(yaw), np.sin(yaw)
    rot[:, 1, 1], rot[:, 2, 2] = np.cos(yaw), 1.0
    origin = head[:, -1, None, HEAD_POS]
    orientation = np.einsum("nij,ntjk->ntik", rot, rot6d_to_matrix(head[..., 0:6]))
    parts = [
        np.einsum("nij,ntj->nti", rot, head[..., HEAD_POS] - origin),
        orientation.reshape(*head.shape[:2], 9),
        np.einsum("nij,ntj->nti", rot, head[..., HEAD_VEL]),
    ]
    if hands is not None:
        rel = hands[..., 0:3] - origin[:, :, None]
        parts.append(np.einsum("nij,ntkj->ntki", rot, rel).reshape(*head.shape[:2], 6))
    return np.concatenate(parts, -1).reshape(len(yaw), -1).astype(np.float32), rot


def targets(head: np.ndarray, joints: np.ndarray, rot: np.ndarray) -> np.ndarray:
    rel = joints - head[..., None, HEAD_POS]
    return np.einsum("nij,ntkj->ntki", rot, rel).reshape(len(head), -1).astype(np.float32)


def train(
    x: np.ndarray, y: np.ndarray, minutes: float, seed: int
) -> tuple[Callable[[np.ndarray], np.ndarray], int]:
    torch.manual_seed(seed)
    xm, xs, ym, ys = x.mean(0), x.std(0) + 1e-6, y.mean(0), y.std(0) + 1e-6
    xt, yt = torch.from_numpy((x - xm) / xs), torch.from_numpy((y - ym) / ys)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 512), torch.nn.GELU(), torch.nn.Linear(512, 512),
        torch.nn.GELU(), torch.nn.Linear(512, y.shape[1]),
    )  # fmt: skip
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    gen, step, t0 = torch.Generator().manual_seed(seed), 0, time.monotonic()
    while time.monotonic() - t0 < 60 * minutes:
        idx = torch.randint(0, len(xt), (256,), generator=gen)
        loss = (net(xt[idx]) - yt[idx]).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
    net.eval()

    def predict(inputs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.from_numpy((inputs - xm) / xs)).numpy() * ys + ym

    return predict, step


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, default=Path("out/generator/train.npz"))
    p.add_argument("--imputer", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--minutes", type=float, default=6.0)
    p.add_argument("--head-only", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from dsposer_ros.evaluation.body_rows import load_truth
    from dsposer_ros.evaluation.generalisation import regime_visibility, run_imputer
    from dsposer_ros.inference.imputer import HandTrajectoryImputer

    with np.load(args.data) as f:
        head, joints = f["head"].astype(np.float64), f["joints"].astype(np.float64)
        hands = None if args.head_only else f["mean"].astype(np.float64)
    x, rot = canonical(head, hands)
    predict, steps = train(x, targets(head, joints, rot), args.minutes, args.seed)
    w = load_truth("test", 40, 20)
    imputed = None
    if not args.head_only:
        imp = HandTrajectoryImputer.from_directory(args.imputer)
        vis = regime_visibility("cone90", w.eval_windows(), seed=0)
        imputed = run_imputer(imp, w.head, w.hands, vis).mean
    xt, rot = canonical(w.head, imputed)
    rel = predict(xt).reshape(*w.joints.shape)
    pred = np.einsum("nji,ntkj->ntki", rot, rel) + w.head[..., None, HEAD_POS]
    per_window = 100 * np.linalg.norm(pred - w.joints, axis=-1).mean((1, 2))
    takes = w.take.astype(str)
    _, group = np.unique(takes, return_inverse=True)
    result = {
        "inputs": "head" if args.head_only else "head + imputed hands (cone90)",
        "minutes": args.minutes, "steps": steps, "train_windows": len(x),
        "mpjpe_cm": float((np.bincount(group, per_window) / np.bincount(group)).mean()),
        "mpjpe_cm_window_mean": float(per_window.mean()),
        **{f"mpjpe_cm_{d}": float(per_window[np.char.startswith(takes, d)].mean())
           for d in ("dataset-1", "dataset-2")},
    }  # fmt: skip
    print(json.dumps(result))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
