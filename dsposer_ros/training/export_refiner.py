"""Export a trained body refiner (training/body_refiner.py) to ONNX beside the diffusion generator
it corrects, and record it in that generator's JSON (key "refiner").

    python -m dsposer_ros.training.export_refiner --ckpt out/refiner/ckpt.pt \
        --val out/refine/val.npz --refine-val out/refine/val_generated.npz \
        --generator models/body_generator

Graph: cond (B, T, 62) float32 (inference.body_condition, mean guidance) + body (B, T, 132)
float32 (the generator's body vectors) -> body (B, T, 132); normalisation inside. The generator
uses it with its `refine` option (inference/diffusion_generator.py).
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
from dsposer_ros.training.body_refiner import BodyRefiner
from dsposer_ros.training.body_regressor import RegressorConfig
from dsposer_ros.training.export_regressor import embed_config, last_log_record
from dsposer_ros.training.train_regressor import (
    generated_bodies,
    load_windows,
    settings_of,
    window_conditions,
)

ONNX_NAME = "body_refiner.onnx"


def load_refiner(path: Path) -> tuple[BodyRefiner, dict]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if ckpt.get("model_kind") != "refiner":
        raise SystemExit(f"{path} is not a refiner checkpoint (train with --refine-data)")
    model = BodyRefiner(RegressorConfig(**ckpt["model_config"]),
                        output=ckpt.get("refiner_output") or "residual")  # fmt: skip
    model.load_state_dict(ckpt["model"])
    model.eval()
    return model, ckpt


def export_onnx(model: BodyRefiner, path: Path, opset: int = 17) -> None:
    t = model.cfg.window
    torch.onnx.export(
        model, (torch.zeros(2, t, COND_DIM), torch.zeros(2, t, BODY_DIM)), str(path),
        input_names=["cond", "body"], output_names=["refined"],
        dynamic_axes={"cond": {0: "batch"}, "body": {0: "batch"}, "refined": {0: "batch"}},
        opset_version=opset, dynamo=False, do_constant_folding=True,
    )  # fmt: skip


def check_parity(
    model: BodyRefiner, path: Path, cond: np.ndarray, body: np.ndarray, tol: float = 1e-4
) -> dict:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feed = {"cond": cond.astype(np.float32), "body": body.astype(np.float32)}
    got = sess.run(None, feed)[0]
    with torch.no_grad():
        want = model(torch.from_numpy(feed["cond"]), torch.from_numpy(feed["body"])).numpy()
    res = {"windows": int(cond.shape[0]), "tolerance_abs": tol,
           "max_abs_body": float(np.abs(got - want).max())}  # fmt: skip
    if res["max_abs_body"] > tol:
        raise SystemExit(f"torch/ONNX parity failed: {res}")
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Export the body refiner beside its generator.")
    p.add_argument("--ckpt", type=Path, required=True)
    p.add_argument("--val", type=Path, required=True, help="windows for the parity check")
    p.add_argument("--refine-val", type=Path, required=True, help="the generator's bodies")
    p.add_argument("--generator", type=Path, default=Path("models/body_generator"))
    p.add_argument("--parity-windows", type=int, default=64)
    args = p.parse_args(argv)
    model, ckpt = load_refiner(args.ckpt)
    path = args.generator / ONNX_NAME
    export_onnx(model, path)
    record = {
        "file": ONNX_NAME,
        "inputs": {"cond": ["batch", model.cfg.window, COND_DIM],
                   "body": ["batch", model.cfg.window, BODY_DIM]},
        "condition_guidance": "mean",
        "output": model.output,  # "residual": added to the generator's body; "body": the body
        "hand_dimensions": int(np.load(args.val)["mean"].shape[-1]),  # what it was trained on
        "model_config": model.cfg.to_dict(),
        "parameters": model.num_params(),
        "loss_weights": ckpt["loss_weights"],
        "training": {"steps": ckpt["step"], "minutes": round(ckpt["elapsed_s"] / 60, 2),
                     "args": ckpt["train_args"]},
    }
    embed_config(path, {k: v for k, v in record.items() if k != "training"})
    record["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    val = load_windows(args.val, args.parity_windows, args.refine_val)
    idx = np.arange(len(val["head"]))
    cond = window_conditions(val, idx, ("mean",), 0.0, np.random.default_rng(0))
    body = generated_bodies(val, idx, None, settings_of(val)[0])
    record["parity"] = check_parity(model, path, cond, body)
    record["validation"] = last_log_record(args.ckpt)
    meta_path = args.generator / GENERATOR_JSON
    meta = json.loads(meta_path.read_text())
    meta["refiner"] = record
    meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB); 'refiner' in {meta_path}")
    print(json.dumps(record["parity"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
