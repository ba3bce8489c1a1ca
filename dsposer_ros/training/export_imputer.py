"""Export a trained imputer checkpoint to ONNX (one graph for the whole ensemble) + JSON.

    python -m dsposer_ros.training.export_imputer --ckpt DIR/ckpt.pt --out models/hand_imputer

Writes DIR/hand_imputer.onnx and DIR/hand_imputer.json. The graph takes normalised canonical
inputs (see dsposer_ros/inference/hand_window.py) and returns every member's mean and variance;
the JSON carries what inference needs to rebuild the pre/post-processing.

Graph I/O (B dynamic, T = window):
    head (B, T, 18) float32, hands (B, T, 2, D) float32, visible (B, T, 2) bool
    [format 2, residual models: + prior (B, T, 2, D) float32, gap (B, T, 2, 3) float32]
    -> member_mean (M, B, T, 2, D) float32, member_var (M, B, T, 2, D) float32
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import torch
from torch import Tensor, nn

from dsposer_ros.inference.hand_window import HAND_DIMENSION_NAMES
from dsposer_ros.training.imputer_model import ImputerConfig
from dsposer_ros.training.residual_imputer import build_imputer

FORMAT_MAE = 1
FORMAT_RESIDUAL = 2
ONNX_NAME = "hand_imputer.onnx"
JSON_NAME = "hand_imputer.json"
INPUT_NAMES = ["head", "hands", "visible"]
RESIDUAL_INPUT_NAMES = [*INPUT_NAMES, "prior", "gap"]
OUTPUT_NAMES = ["member_mean", "member_var"]


class _ExportWrapper(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, head: Tensor, hands: Tensor, visible: Tensor, prior: Tensor | None = None,
                gap: Tensor | None = None) -> tuple[Tensor, Tensor]:
        return self.model(head, hands, visible, prior, gap)


def load_checkpoint(path: Path) -> tuple[nn.Module, dict]:
    """Rebuild the model from a self-describing checkpoint; returns (model in eval mode, ckpt)."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    model = build_imputer(ImputerConfig(**ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, ckpt


def export_onnx(model: nn.Module, path: Path, opset: int = 17) -> None:
    cfg = model.cfg
    b, t, d = 2, cfg.window, cfg.hand_dim
    args: tuple[Tensor, ...] = (torch.zeros(b, t, cfg.head_dim), torch.zeros(b, t, 2, d),
                                torch.ones(b, t, 2, dtype=torch.bool))
    names = INPUT_NAMES
    if cfg.residual:
        args = (*args, torch.zeros(b, t, 2, d), torch.zeros(b, t, 2, cfg.gap_dim))
        names = RESIDUAL_INPUT_NAMES
    dyn = {**{n: {0: "batch"} for n in names},
           "member_mean": {1: "batch"}, "member_var": {1: "batch"}}
    torch.onnx.export(_ExportWrapper(model), args, str(path), input_names=names,
                      output_names=OUTPUT_NAMES, dynamic_axes=dyn, opset_version=opset,
                      dynamo=False, do_constant_folding=True)


def check_parity(model: nn.Module, onnx_path: Path, ckpt: dict, split: str, n: int,
                 tol: float = 1e-4) -> dict:
    """Max |torch - onnx| of member means/variances on n real windows of a split."""
    import numpy as np
    import onnxruntime as ort

    from dsposer_ros.data.windows import load_windows
    from dsposer_ros.inference.hand_window import CanonicalisationConfig, Normalisation
    from dsposer_ros.training.imputer_data import Preparation, val_visibility

    w = load_windows(split, window=model.cfg.window, hand_repr=ckpt["hand_repr"])
    sel = np.random.default_rng(0).choice(len(w.head), min(n, len(w.head)), replace=False)
    hands_w = np.asarray(w.hands)[sel]
    vis = val_visibility(np.asarray(w.head_pose)[sel], hands_w, "mixed")
    prep = Preparation(Normalisation.from_dict(ckpt["normalisation"]),
                       CanonicalisationConfig(**ckpt["canonicalisation"]),
                       np.asarray(ckpt.get("prior_offsets", np.zeros((2, model.cfg.hand_dim)))),
                       ckpt.get("prior_kind", "world"))
    x = prep.batch(np.asarray(w.head)[sel], np.where(vis[..., None], hands_w, 0.0), vis)
    feed = {"head": x.head.numpy(), "hands": x.hands.numpy(), "visible": vis}
    if model.cfg.residual:
        feed.update(prior=x.prior.numpy(), gap=x.gap.numpy())
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    mo, vo = sess.run(None, feed)
    with torch.no_grad():
        mt, vt = model(*(torch.from_numpy(v) for v in feed.values()))
    res = {"split": split, "windows": len(sel), "tolerance_abs": tol,
           "max_abs_mean": float(np.abs(mo - mt.numpy()).max()),
           "max_abs_var": float(np.abs(vo - vt.numpy()).max())}
    if max(res["max_abs_mean"], res["max_abs_var"]) > tol:
        raise SystemExit(f"torch/ONNX parity failed: {res}")
    return res


def metadata(ckpt: dict, onnx_path: Path, extra: dict | None = None) -> dict:
    cfg = ckpt["model_config"]
    hand_repr = ckpt["hand_repr"]
    residual = bool(cfg.get("residual", False))
    prior = ({"prior_offsets": ckpt["prior_offsets"],
              "prior_kind": ckpt.get("prior_kind", "world")} if residual else {})
    return {
        "format_version": FORMAT_RESIDUAL if residual else FORMAT_MAE,
        "onnx_file": onnx_path.name,
        "onnx_sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "inputs": RESIDUAL_INPUT_NAMES if residual else INPUT_NAMES,
        **prior,
        "outputs": OUTPUT_NAMES,
        "window": cfg["window"],
        "fps": 30.0,
        "hand_representation": hand_repr,
        "hand_dimensions": cfg["hand_dim"],
        "dimension_names": list(HAND_DIMENSION_NAMES[hand_repr]),
        "ensemble_size": cfg["n_members"],
        "model_config": cfg,
        "normalisation": ckpt["normalisation"],
        "canonicalisation": ckpt["canonicalisation"],
        "variance_scale": 1.0,
        "training": {"step": ckpt["step"], "elapsed_s": round(ckpt.get("elapsed_s", 0.0), 1),
                     "args": ckpt["train_args"]},
        **(extra or {}),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Export the hand imputer ensemble to ONNX + JSON.")
    p.add_argument("--ckpt", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--parity-split", default=None,
                   help="also check torch/ONNX parity on real windows of this split (e.g. val)")
    p.add_argument("--parity-windows", type=int, default=256)
    args = p.parse_args(argv)
    model, ckpt = load_checkpoint(args.ckpt)
    args.out.mkdir(parents=True, exist_ok=True)
    onnx_path = args.out / ONNX_NAME
    export_onnx(model, onnx_path, args.opset)
    extra = {}
    if args.parity_split:
        extra["parity"] = check_parity(model, onnx_path, ckpt, args.parity_split,
                                       args.parity_windows)
        print(f"parity: {extra['parity']}")
    meta = metadata(ckpt, onnx_path, extra)
    # variance_scale starts at 1.0 for every export: a scale fitted for other weights would be
    # wrong; refit it with `evaluation.imputation --split val --fit-scale-on val --write-scale`.
    json_path = args.out / JSON_NAME
    json_path.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {onnx_path} ({onnx_path.stat().st_size / 1e6:.2f} MB) and {json_path}")


if __name__ == "__main__":
    main()
