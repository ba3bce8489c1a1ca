"""A head-only regressor of the hands: the learned baseline of the imputation evaluation.

    python -m dsposer_ros.training.head_regressor --out models/hand_head_regressor --max-minutes 6

An MLP sees only the 40-frame head window (canonical, normalised as the imputer's inputs) and
regresses both wrist positions over the whole window; it never sees a hand. Trained on the same
augmented train-split windows as the imputer (training.augment), with an L1 loss on normalised
positions. Writes DIR/head_regressor.onnx + DIR/head_regressor.json (read by
inference.head_regressor) and DIR/ckpt.pt.

Graph: head (B, T, 18) float32 -> hands (B, T, 2, 3) float32, normalised canonical.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from dsposer_ros.inference.hand_window import CanonicalisationConfig
from dsposer_ros.training.augment import AugmentConfig, TakeSampler
from dsposer_ros.training.imputer_data import TrainBatches, fit_preparation

ONNX_NAME = "head_regressor.onnx"
JSON_NAME = "head_regressor.json"
FORMAT_VERSION = 1


@dataclass
class HeadRegressorConfig:
    window: int = 40
    head_dim: int = 18
    hidden: int = 512
    layers: int = 3

    def to_dict(self) -> dict:
        return asdict(self)


class HeadRegressor(nn.Module):
    def __init__(self, cfg: HeadRegressorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        dims = [cfg.window * cfg.head_dim] + [cfg.hidden] * (cfg.layers - 1)
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(dims))
        self.out = nn.Linear(dims[-1], cfg.window * 2 * 3)

    def forward(self, head: Tensor) -> Tensor:
        """head (B, T, 18) -> hands (B, T, 2, 3)."""
        x = head.flatten(1)
        for layer in self.hidden:
            x = F.gelu(layer(x))
        return self.out(x).reshape(head.shape[0], self.cfg.window, 2, 3)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Train the head-only hand regressor baseline.")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--data", choices=["bandai", "synthetic"], default="bandai")
    p.add_argument("--synthetic-n", type=int, default=64)
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument("--window", type=int, default=40)
    p.add_argument("--hidden", type=int, default=512)
    p.add_argument("--steps", type=int, default=100000)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--max-minutes", type=float, default=6.0)
    p.add_argument(
        "--no-augment",
        action="store_true",
        help="plain windows of the takes (the imputer's augmentations off)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    from dsposer_ros.training.train_imputer import load_takes

    args.hand_repr = "position"
    aug = AugmentConfig.none() if args.no_augment else AugmentConfig()
    sampler = TakeSampler(load_takes("train", args), args.window, aug, args.seed)
    batches = TrainBatches(sampler, 3, "cone90", args.seed + 7)
    prep = fit_preparation(*batches.world(4096)[:2], CanonicalisationConfig())
    cfg = HeadRegressorConfig(window=args.window, hidden=args.hidden)
    model = HeadRegressor(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.01)
    t0, step = time.time(), 0
    horizon = 60 * args.max_minutes
    while step < args.steps and time.time() - t0 < horizon:
        x = prep.batch(*batches.world(args.batch))
        frac = min(1.0, (time.time() - t0) / horizon)
        for g in opt.param_groups:
            g["lr"] = args.lr * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * frac)))
        loss = (model(x.head) - x.hands).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if step % 200 == 0:
            print(
                json.dumps(
                    {
                        "step": step,
                        "loss": round(loss.item(), 4),
                        "elapsed_s": round(time.time() - t0, 1),
                    }
                ),
                flush=True,
            )
    model.eval()
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(
        {"model": model.state_dict(), "config": cfg.to_dict(), "step": step}, args.out / "ckpt.pt"
    )
    onnx_path = args.out / ONNX_NAME
    torch.onnx.export(
        model,
        (torch.zeros(2, cfg.window, cfg.head_dim),),
        str(onnx_path),
        input_names=["head"],
        output_names=["hands"],
        opset_version=17,
        dynamic_axes={"head": {0: "batch"}, "hands": {0: "batch"}},
        dynamo=False,
    )
    meta = {
        "format_version": FORMAT_VERSION,
        "onnx_file": ONNX_NAME,
        "onnx_sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "window": cfg.window,
        "model_config": cfg.to_dict(),
        "normalisation": prep.norm.to_dict(),
        "canonicalisation": prep.canon.to_dict(),
        "training": {
            "step": step,
            "elapsed_s": round(time.time() - t0, 1),
            "args": {k: str(v) for k, v in vars(args).items()},
        },
    }
    (args.out / JSON_NAME).write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {onnx_path} ({onnx_path.stat().st_size / 1e6:.2f} MB) after {step} steps")


if __name__ == "__main__":
    main()
