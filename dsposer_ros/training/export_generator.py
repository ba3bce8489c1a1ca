"""Export a trained body diffusion checkpoint to ONNX + body_generator.json.

    python -m dsposer_ros.training.export_generator --ckpt out/diffusion/ckpt.pt \
        --out models/body_generator --parity-data out/generator/val.npz

Writes DIR/denoiser.onnx (the model config in its metadata, key "dsposer_body_generator") and
DIR/body_generator.json: kind "diffusion", window, fps, the model config and schedule, the
run-time defaults (steps, samples, guidance, uncertainty), default_offsets_m (mean bone offsets of
the training windows), the VQ-VAE it decodes with (path relative to DIR and its decoder's
sha256), training details and, with --parity-data, the torch/ONNX parity check.

Graph I/O (B dynamic, T = window): tokens (B, T) int64 (codes, K = [MASK]), step (B,) int64,
cond (B, T, 62) float32 (inference.body_condition) -> log_probs (B, T, K) float32.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.inference.body_condition import COND_DIM
from dsposer_ros.training.body_diffusion import BodyDenoiser, DiffusionConfig

FORMAT_VERSION = 1
DENOISER_NAME = "denoiser.onnx"
JSON_NAME = "body_generator.json"
METADATA_KEY = "dsposer_body_generator"
DEFAULT_RUNTIME = {"steps": 4, "samples": 1, "guidance": "sample", "uncertainty": "aleatoric"}


def load_checkpoint(path: Path) -> tuple[BodyDenoiser, dict]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    model = BodyDenoiser(DiffusionConfig(**ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, ckpt


def export_onnx(model: BodyDenoiser, out_dir: Path, opset: int = 17) -> Path:
    cfg = model.cfg
    path = out_dir / DENOISER_NAME
    tokens = torch.full((2, cfg.window), cfg.codebook_size, dtype=torch.int64)
    step = torch.full((2,), cfg.num_steps, dtype=torch.int64)
    cond = torch.zeros(2, cfg.window, COND_DIM)
    torch.onnx.export(
        model,
        (tokens, step, cond),
        str(path),
        input_names=["tokens", "step", "cond"],
        output_names=["log_probs"],
        dynamic_axes={n: {0: "batch"} for n in ("tokens", "step", "cond", "log_probs")},
        opset_version=opset,
        dynamo=False,
        do_constant_folding=True,
    )
    return path


def embed_config(path: Path, config: dict) -> None:
    import onnx

    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {METADATA_KEY: json.dumps(config)})
    onnx.save(model, str(path))


def check_parity(
    model: BodyDenoiser, path: Path, cond: np.ndarray, seed: int = 0, tol: float = 1e-3
) -> dict:
    """torch vs onnxruntime log-probs on conditions (N, T, 62) at random tokens and steps."""
    import onnxruntime as ort

    cfg = model.cfg
    rng = np.random.default_rng(seed)
    n = cond.shape[0]
    tokens = rng.integers(0, cfg.codebook_size + 1, (n, cfg.window)).astype(np.int64)
    step = rng.integers(1, cfg.num_steps + 1, n).astype(np.int64)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {"tokens": tokens, "step": step, "cond": cond.astype(np.float32)}
    onnx_out = sess.run(None, feeds)[0]
    with torch.no_grad():
        torch_out = model(*(torch.from_numpy(v) for v in feeds.values())).numpy()
    res = {
        "windows": int(n),
        "tolerance_abs": tol,
        "max_abs_log_prob": float(np.abs(onnx_out - torch_out).max()),
        "argmax_equal_fraction": float((onnx_out.argmax(-1) == torch_out.argmax(-1)).mean()),
    }
    if res["max_abs_log_prob"] > tol:
        raise SystemExit(f"torch/ONNX parity failed: {res}")
    return res


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def default_offsets(data_path: Path) -> list:
    with np.load(data_path, allow_pickle=False) as f:
        return np.round(f["offsets"].astype(np.float64).mean(0), 5).tolist()


def metadata(
    model: BodyDenoiser, ckpt: dict, onnx_path: Path, out_dir: Path, vqvae: Path, extra: dict
) -> dict:
    cfg = model.cfg
    vq_meta = json.loads((vqvae / "body_vqvae.json").read_text())
    decoder = vqvae / vq_meta["decoder_file"]
    if int(vq_meta["codebook_size"]) != cfg.codebook_size:
        raise SystemExit(f"{vqvae} has {vq_meta['codebook_size']} codes, model {cfg.codebook_size}")
    return {
        "format_version": FORMAT_VERSION,
        "kind": "diffusion",
        "denoiser_file": onnx_path.name,
        "denoiser_sha256": _sha256(onnx_path),
        "window": cfg.window,
        "fps": float(vq_meta.get("fps", 30.0)),
        "cond_dim": COND_DIM,
        "model_config": cfg.to_dict(),
        "parameters": model.num_params(),
        "schedule": {
            "type": "mask_and_replace_linear",
            "num_steps": cfg.num_steps,
            "codebook_size": cfg.codebook_size,
            "gamma_end": cfg.gamma_end,
            "replace_end": round(1.0 - cfg.gamma_end, 6),
            "formulas": "dsposer_ros/inference/discrete_diffusion.py",
        },
        "defaults": dict(DEFAULT_RUNTIME),
        "vqvae": {
            "path": os.path.relpath(vqvae.resolve(), out_dir.resolve()),
            "decoder_file": vq_meta["decoder_file"],
            "decoder_sha256": _sha256(decoder),
            # the decoder on code distributions (decode_expected), where the VQ-VAE has one
            **{k: vq_meta[k] for k in ("expected_decoder_file", "expected_decoder_sha256")
               if k in vq_meta},
        },
        "training": {
            "step": ckpt["step"],
            "elapsed_s": round(ckpt.get("elapsed_s", 0.0), 1),
            "world_size": ckpt.get("world_size", 1),
            "args": ckpt["train_args"],
        },
        **extra,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Export the body diffusion model to ONNX + JSON.")
    p.add_argument("--ckpt", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--vqvae", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--offsets-data", type=Path, default=None, help="default: the training data")
    p.add_argument("--parity-data", type=Path, default=None, help="windows (.npz) for parity")
    p.add_argument("--parity-windows", type=int, default=128)
    for key, value in DEFAULT_RUNTIME.items():
        p.add_argument(f"--default-{key}", type=type(value), default=value)
    args = p.parse_args(argv)
    model, ckpt = load_checkpoint(args.ckpt)
    args.out.mkdir(parents=True, exist_ok=True)
    path = export_onnx(model, args.out, args.opset)
    embed_config(
        path,
        {
            "format_version": FORMAT_VERSION,
            "model_config": model.cfg.to_dict(),
            "training_step": ckpt["step"],
        },
    )
    extra: dict = {}
    offsets_data = args.offsets_data or Path(ckpt["train_args"]["data"])
    extra["default_offsets_m"] = default_offsets(offsets_data)
    if args.parity_data:
        from dsposer_ros.training.diffusion_batches import fixed_conditions

        with np.load(args.parity_data, allow_pickle=False) as f:
            n = min(args.parity_windows, len(f["codes"]))
            keys = ("head", "mean", "aleatoric", "epistemic")
            data = {k: f[k][:n] for k in keys}
        cond = fixed_conditions(data, "sample", "aleatoric")
        extra["parity"] = {"data": str(args.parity_data), **check_parity(model, path, cond)}
        print(f"parity: {extra['parity']}")
    meta = metadata(model, ckpt, path, args.out, args.vqvae, extra)
    meta["defaults"] = {k: getattr(args, f"default_{k}") for k in DEFAULT_RUNTIME}
    (args.out / JSON_NAME).write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) and {args.out / JSON_NAME}")
    return 0


if __name__ == "__main__":
    main()
