"""Training and validation windows for the body generator: bodies, their VQ-VAE codes, and the
hands the committed imputer gives under the visibility regimes users meet (numpy + onnxruntime).

    python -m dsposer_ros.training.generator_data --split train --stride 6 \
        --out out/generator/train.npz

The generator must learn from what it will see at run time, not from ground truth: every window's
hands are imputed by models/hand_imputer from a visibility mask drawn from the imputer's training
mixture (signals.visibility_regimes.RegimeMix: 90 deg cone, 60-120 deg cones, pitched camera,
device spans, random spans), with a share of windows seen on every frame (dense) and a share with
no hand seen at all. The file holds, per window N of T frames:
    head (N, T, 18), hands_gt (N, T, 2, 9), visible (N, T, 2), mean / aleatoric / epistemic
    (N, T, 2, 9), body (N, T, 132) float16 (data.body_repr), offsets (N, 22, 3), codes (N, T) int16,
    joints (N, T, 22, 3) float16 (for metrics), take (N,), regime (N,) str
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.signals.visibility_regimes import sample_mixed

DENSE_SHARE = 0.1  # windows with both hands seen on every frame
UNSEEN_SHARE = 0.05  # windows with no hand seen at all


def regime_masks(
    head_pose: np.ndarray, hands: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Visibility (N, T, 2) and the regime name of each window (mixed, dense or unseen)."""
    pos = head_pose[..., :3].astype(np.float64)
    rot = quat_to_matrix(head_pose[..., 3:].astype(np.float64))
    vis = sample_mixed(pos, rot, hands[..., :3].astype(np.float64), rng)
    n = vis.shape[0]
    u = rng.uniform(size=n)
    regime = np.full(n, "mixed", dtype="<U8")
    dense, unseen = u < DENSE_SHARE, (u >= DENSE_SHARE) & (u < DENSE_SHARE + UNSEEN_SHARE)
    vis[dense], regime[dense] = True, "dense"
    vis[unseen], regime[unseen] = False, "unseen"
    return vis, regime


def build(
    split: str,
    stride: int,
    imputer_dir: Path,
    vqvae_dir: Path,
    seed: int = 0,
    batch: int = 512,
    limit: int | None = None,
) -> dict[str, np.ndarray]:
    from dsposer_ros.data.windows import load_windows
    from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec
    from dsposer_ros.inference.imputer import HandTrajectoryImputer

    imp = HandTrajectoryImputer.from_directory(imputer_dir)
    codec = OnnxBodyCodec(vqvae_dir)
    w = load_windows(split, window=imp.window, stride=stride)
    n = len(w) if limit is None else min(limit, len(w))
    rng = np.random.default_rng(seed)
    vis, regime = regime_masks(w.head_pose[:n], w.hands[:n], rng)
    keys = ("mean", "aleatoric", "epistemic", "body", "offsets", "codes")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    t0 = time.monotonic()
    for i in range(0, n, batch):
        sl = slice(i, min(i + batch, n))
        out = imp.impute_batch(w.head[sl], w.hands[sl], vis[sl])
        parts["mean"].append(out.mean.astype(np.float32))
        parts["aleatoric"].append(out.aleatoric.astype(np.float32))
        parts["epistemic"].append(out.epistemic.astype(np.float32))
        b = encode_body(w.joints[sl], w.joint_rot6d[sl], w.head[sl])
        parts["body"].append(b.body.astype(np.float16))
        parts["offsets"].append(b.offsets_m.astype(np.float32))
        parts["codes"].append(codec.encode(b.body).astype(np.int16))
        elapsed = time.monotonic() - t0
        print(f"\r{split}: {sl.stop}/{n} windows, {elapsed:.0f} s", end="", flush=True)
    print()
    data = {k: np.concatenate(v) for k, v in parts.items()}
    data.update(
        head=w.head[:n].astype(np.float32),
        hands_gt=w.hands[:n].astype(np.float32),
        visible=vis,
        joints=w.joints[:n].astype(np.float16),
        take=w.take[:n],
        regime=regime,
    )
    return data


def load(path: str | Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Windows for body-generator training.")
    p.add_argument("--split", default="train")
    p.add_argument("--stride", type=int, default=8)
    p.add_argument("--imputer", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--vqvae", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, default=None, help="at most this many windows")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    data = build(args.split, args.stride, args.imputer, args.vqvae, args.seed, limit=args.limit)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **data)
    share = {r: float(np.mean(data["regime"] == r)) for r in ("mixed", "dense", "unseen")}
    print(f"wrote {args.out}: {len(data['head'])} windows, regimes {share}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
