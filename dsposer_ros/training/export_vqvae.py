"""Export a trained body VQ-VAE checkpoint to ONNX (encoder and decoder) + JSON.

    python -m dsposer_ros.training.export_vqvae --ckpt DIR/ckpt.pt --out models/body_vqvae

Writes DIR/body_encoder.onnx, DIR/body_decoder.onnx, DIR/body_decoder_expected.onnx (the decoder
on code distributions, training.expected_decoder) and DIR/body_vqvae.json (the model config,
the body-vector layout, training details and, with --parity-split, the torch/ONNX parity check);
each ONNX file also carries the model config in its metadata (key "dsposer_body_vqvae").
Both graphs hold the normalisation and the codebook, so they take and give raw body vectors
(dsposer_ros/data/body_repr.py).

Graph I/O (B dynamic, T = window, T' = tokens = T for the paper's stride 1):
    body_encoder: body (B, T, 132) float32 -> codes (B, T') int64
    body_decoder: codes (B, T') int64 -> body (B, T, 132) float32
At stride 1 the decoder's time axis is dynamic too and the JSON's decoder_reach_frames says how
many earlier codes a frame depends on, so a live stream decodes only a window's newest frames
(training.body_vqvae.decoder_reach).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from dsposer_ros.data.body_repr import BODY_DIM
from dsposer_ros.training.body_vqvae import BodyVQVAE, VQVAEConfig, decoder_reach
from dsposer_ros.training.expected_decoder import write_expected_decoder

FORMAT_VERSION = 1
ENCODER_NAME = "body_encoder.onnx"
DECODER_NAME = "body_decoder.onnx"
JSON_NAME = "body_vqvae.json"
METADATA_KEY = "dsposer_body_vqvae"
BODY_LAYOUT = (
    "rot6d (22 joints x 6, row-major; joint 0 = pelvis rotation in the canonical frame, "
    "others local R_parent^T R_j); the head joint is placed on the headset; "
    "see dsposer_ros/data/body_repr.py"
)


class _Encoder(nn.Module):
    def __init__(self, model: BodyVQVAE) -> None:
        super().__init__()
        self.model = model

    def forward(self, body: Tensor) -> Tensor:
        return self.model.encode(body)


class _Decoder(nn.Module):
    def __init__(self, model: BodyVQVAE) -> None:
        super().__init__()
        self.model = model

    def forward(self, codes: Tensor) -> Tensor:
        return self.model.decode(codes)


def load_checkpoint(path: Path) -> tuple[BodyVQVAE, dict]:
    """Rebuild the model from a self-describing checkpoint; returns (model in eval mode, ckpt)."""
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    model = BodyVQVAE(VQVAEConfig(**ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, ckpt


def export_onnx(model: BodyVQVAE, out_dir: Path, opset: int = 17) -> tuple[Path, Path]:
    cfg = model.cfg
    enc, dec = out_dir / ENCODER_NAME, out_dir / DECODER_NAME
    body = torch.zeros(2, cfg.window, BODY_DIM)
    codes = torch.zeros(2, cfg.tokens, dtype=torch.int64)
    common = {"opset_version": opset, "dynamo": False, "do_constant_folding": True}
    torch.onnx.export(
        _Encoder(model),
        (body,),
        str(enc),
        input_names=["body"],
        output_names=["codes"],
        dynamic_axes={"body": {0: "batch"}, "codes": {0: "batch"}},
        **common,
    )
    dec_axes = {0: "batch", 1: "time"} if decoder_reach(cfg) is not None else {0: "batch"}
    torch.onnx.export(
        _Decoder(model),
        (codes,),
        str(dec),
        input_names=["codes"],
        output_names=["body"],
        dynamic_axes={"codes": dec_axes, "body": dec_axes},
        **common,
    )
    return enc, dec


def embed_config(path: Path, config: dict) -> None:
    """Store the config in the ONNX file's metadata (key METADATA_KEY), so it travels with it."""
    import onnx

    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {METADATA_KEY: json.dumps(config)})
    onnx.save(model, str(path))


def check_parity(model: BodyVQVAE, out_dir: Path, body: np.ndarray, tol: float = 1e-4) -> dict:
    """torch vs onnxruntime on body vectors (N, T, 132): share of equal codes, max |decoded|."""
    import onnxruntime as ort

    opts = {"providers": ["CPUExecutionProvider"]}
    enc = ort.InferenceSession(str(out_dir / ENCODER_NAME), **opts)
    dec = ort.InferenceSession(str(out_dir / DECODER_NAME), **opts)
    body = body.astype(np.float32)
    codes_onnx = enc.run(None, {"body": body})[0]
    with torch.no_grad():
        codes_torch = model.encode(torch.from_numpy(body))
        decoded_torch = model.decode(codes_torch).numpy()
    decoded_onnx = dec.run(None, {"codes": codes_torch.numpy()})[0]
    res = {
        "windows": int(body.shape[0]),
        "tolerance_abs": tol,
        "codes_equal_fraction": float((codes_onnx == codes_torch.numpy()).mean()),
        "max_abs_decoded": float(np.abs(decoded_onnx - decoded_torch).max()),
    }
    if res["max_abs_decoded"] > tol or res["codes_equal_fraction"] < 0.999:
        raise SystemExit(f"torch/ONNX parity failed: {res}")
    return res


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def metadata(model: BodyVQVAE, ckpt: dict, enc: Path, dec: Path, extra: dict | None = None) -> dict:
    cfg = model.cfg
    return {
        "format_version": FORMAT_VERSION,
        "encoder_file": enc.name,
        "encoder_sha256": _sha256(enc),
        "decoder_file": dec.name,
        "decoder_sha256": _sha256(dec),
        "window": cfg.window,
        "tokens": cfg.tokens,
        "codebook_size": cfg.codebook_size,
        "decoder_reach_frames": decoder_reach(cfg),
        "fps": 30.0,
        "body_dim": BODY_DIM,
        "body_layout": BODY_LAYOUT,
        "canonical_frame": "hand imputer's: headset x, y and yaw at the newest frame, z = 0",
        "bone_offsets": "per window, from the wearer's skeleton (body_repr.bone_offsets)",
        "model_config": cfg.to_dict(),
        "parameters": {
            "encoder": model.num_params(model.encoder),
            "decoder": model.num_params(model.decoder),
        },
        "loss_weights": ckpt["loss_weights"],
        "training": {
            "step": ckpt["step"],
            "elapsed_s": round(ckpt.get("elapsed_s", 0.0), 1),
            "world_size": ckpt.get("world_size", 1),
            "args": ckpt["train_args"],
        },
        **(extra or {}),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Export the body VQ-VAE to ONNX + JSON.")
    p.add_argument("--ckpt", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--opset", type=int, default=17)
    p.add_argument(
        "--parity-split",
        default=None,
        help="also check torch/ONNX parity on real windows of this split (e.g. val)",
    )
    p.add_argument("--parity-windows", type=int, default=256)
    args = p.parse_args(argv)
    model, ckpt = load_checkpoint(args.ckpt)
    args.out.mkdir(parents=True, exist_ok=True)
    enc, dec = export_onnx(model, args.out, args.opset)
    for path in (enc, dec):
        embed_config(
            path,
            {
                "format_version": FORMAT_VERSION,
                "model_config": model.cfg.to_dict(),
                "body_layout": BODY_LAYOUT,
                "training_step": ckpt["step"],
            },
        )
    extra = {}
    if args.parity_split:
        from dsposer_ros.data.body_repr import encode_body
        from dsposer_ros.data.windows import load_windows

        w = load_windows(args.parity_split, window=model.cfg.window)
        sel = np.random.default_rng(0).choice(
            len(w), min(args.parity_windows, len(w)), replace=False
        )
        body = encode_body(w.joints[sel], w.joint_rot6d[sel], w.head[sel]).body
        extra["parity"] = {"split": args.parity_split, **check_parity(model, args.out, body)}
        print(f"parity: {extra['parity']}")
    meta = metadata(model, ckpt, enc, dec, extra)
    # the decoder on code distributions, for the generator's decode_expected
    meta.update(write_expected_decoder(args.out, meta))
    (args.out / JSON_NAME).write_text(json.dumps(meta, indent=1) + "\n")
    size = (enc.stat().st_size + dec.stat().st_size) / 1e6
    print(f"wrote {enc}, {dec} ({size:.2f} MB) and {args.out / JSON_NAME}")
    return 0


if __name__ == "__main__":
    main()
