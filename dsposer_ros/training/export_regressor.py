"""Export a trained body regressor checkpoint to ONNX + body_generator.json ("kind": "regression").

    python -m dsposer_ros.training.export_regressor --ckpt out/regressor/ckpt.pt \
        --data out/generator/train.npz --val out/generator/val.npz --out models/body_regressor

Graph: cond (B, T, 62) float32 (inference.body_condition) -> body (B, T, 132) float32
(data.body_repr); the normalisation of both is inside. The JSON holds what the run-time generator
(inference.regression_generator) needs: window, fps, the model config, the guidance it was trained
with and its default, default_offsets_m (the mean training bone offsets, for a wearer whose skeleton
is unknown), the training arguments and figures, the torch/ONNX parity and the graph's sha256; the
ONNX metadata (key "dsposer_body_generator") carries the same config.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from dsposer_ros.data.body_repr import BODY_DIM
from dsposer_ros.inference.body_condition import COND_DIM
from dsposer_ros.inference.body_generator import GENERATOR_JSON
from dsposer_ros.training.body_regressor import BodyRegressor, RegressorConfig
from dsposer_ros.training.train_regressor import load_windows, window_conditions

FORMAT_VERSION = 1
ONNX_NAME = "regressor.onnx"
METADATA_KEY = "dsposer_body_generator"


def load_checkpoint(path: Path) -> tuple[BodyRegressor, dict]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    model = BodyRegressor(RegressorConfig(**ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, ckpt


def export_onnx(model: BodyRegressor, path: Path, opset: int = 17) -> None:
    cond = torch.zeros(2, model.cfg.window, COND_DIM)
    torch.onnx.export(
        model,
        (cond,),
        str(path),
        input_names=["cond"],
        output_names=["body"],
        dynamic_axes={"cond": {0: "batch"}, "body": {0: "batch"}},
        opset_version=opset,
        dynamo=False,
        do_constant_folding=True,
    )


def embed_config(path: Path, config: dict) -> None:
    import onnx

    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {METADATA_KEY: json.dumps(config)})
    onnx.save(model, str(path))


def check_parity(model: BodyRegressor, path: Path, cond: np.ndarray, tol: float = 1e-4) -> dict:
    """torch vs onnxruntime on conditions (N, T, 62): max |body difference|."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"cond": cond.astype(np.float32)})[0]
    with torch.no_grad():
        want = model(torch.from_numpy(cond.astype(np.float32))).numpy()
    res = {"windows": int(cond.shape[0]), "tolerance_abs": tol}
    res["max_abs_body"] = float(np.abs(got - want).max())
    if res["max_abs_body"] > tol:
        raise SystemExit(f"torch/ONNX parity failed: {res}")
    return res


def mean_offsets(data_path: Path) -> np.ndarray:
    with np.load(data_path, allow_pickle=False) as f:
        return f["offsets"].astype(np.float64).mean(axis=0)


def last_log_record(ckpt_path: Path) -> dict:
    log = ckpt_path.parent / "log.jsonl"
    lines = log.read_text().splitlines() if log.exists() else []
    return json.loads(lines[-1]) if lines else {}


def metadata(model: BodyRegressor, ckpt: dict, onnx_path: Path, offsets: np.ndarray) -> dict:
    args = ckpt["train_args"]
    modes = list(args["guidance"])
    return {
        "format_version": FORMAT_VERSION,
        "kind": "regression",
        "onnx_file": onnx_path.name,
        "sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "window": model.cfg.window,
        "fps": 30.0,
        "cond_dim": COND_DIM,
        "body_dim": BODY_DIM,
        "inputs": {"cond": ["batch", model.cfg.window, COND_DIM]},
        "outputs": {"body": ["batch", model.cfg.window, BODY_DIM]},
        "condition_layout": "dsposer_ros/inference/body_condition.py",
        "body_layout": "dsposer_ros/data/body_repr.py (22 x 6D; head joint on the headset)",
        "guidance": "mean",
        "guidance_modes_trained": modes,
        "uncertainty": "total",
        "head_only_share": args["head_only_share"],
        "default_offsets_m": np.round(offsets, 6).tolist(),
        "model_config": model.cfg.to_dict(),
        "parameters": model.num_params(),
        "loss_weights": ckpt["loss_weights"],
        "training": {
            "steps": ckpt["step"],
            "minutes": round(ckpt["elapsed_s"] / 60, 2),
            "args": args,
        },
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Export the body regressor to ONNX + JSON.")
    p.add_argument("--ckpt", type=Path, required=True)
    p.add_argument("--data", type=Path, required=True, help="training windows (mean offsets)")
    p.add_argument("--val", type=Path, required=True, help="windows for the parity check")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--parity-windows", type=int, default=64)
    args = p.parse_args(argv)
    model, ckpt = load_checkpoint(args.ckpt)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / ONNX_NAME
    export_onnx(model, path)
    offsets = mean_offsets(args.data)
    meta = metadata(model, ckpt, path, offsets)
    embed_config(path, {k: v for k, v in meta.items() if k not in ("sha256", "training")})
    meta["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    val = load_windows(args.val, args.parity_windows)
    idx = np.arange(len(val["head"]))
    modes = tuple(meta["guidance_modes_trained"])
    cond = window_conditions(val, idx, modes, 0.2, np.random.default_rng(0))
    meta["parity"] = check_parity(model, path, cond)
    meta["validation"] = last_log_record(args.ckpt)
    (args.out / GENERATOR_JSON).write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) and {args.out / GENERATOR_JSON}")
    print(json.dumps(meta["parity"]))
    return 0


if __name__ == "__main__":
    main()
