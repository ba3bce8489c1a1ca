"""Give an exported body decoder a dynamic time axis, as export_vqvae now writes it.

    python scripts/relax_decoder_time_axis.py models/body_vqvae models/body_generator

The committed decoder was exported with its time axis fixed at the window (40), and its
checkpoint is not kept, so it cannot be exported again. Its graph is convolutions only: this
changes the declared shapes of its input and output, nothing else, then checks that whole windows
decode to the same bits as before and that a window's last n + reach codes give its newest n frames,
and records the new sha256 (and decoder_reach_frames) in the VQ-VAE's and the generators' JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from dsposer_ros.training.body_vqvae import VQVAEConfig, decoder_reach
from dsposer_ros.training.export_vqvae import JSON_NAME


def _decode(model: bytes, codes: np.ndarray) -> np.ndarray:
    sess = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    return sess.run(None, {"codes": codes})[0]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("vqvae", type=Path)
    p.add_argument("generators", type=Path, nargs="*", help="generator folders using it")
    args = p.parse_args(argv)
    meta_path = args.vqvae / JSON_NAME
    meta = json.loads(meta_path.read_text())
    path = args.vqvae / meta["decoder_file"]
    old = path.read_bytes()
    reach = decoder_reach(VQVAEConfig(**meta["model_config"]))
    if reach is None:
        raise SystemExit("stride > 1: frames do not map one to one to codes; nothing to do")
    graph = onnx.load_from_string(old)
    for value in (*graph.graph.input, *graph.graph.output):
        dim = value.type.tensor_type.shape.dim[1]
        dim.ClearField("dim_value")
        dim.dim_param = "time"
    del graph.graph.value_info[:]  # inferred shapes that named the old length
    new = graph.SerializeToString()
    codes = np.random.default_rng(0).integers(0, meta["codebook_size"], (64, meta["tokens"]))
    whole = _decode(old, codes)
    if not np.array_equal(_decode(new, codes), whole):
        raise SystemExit("the relaxed graph decodes whole windows differently: not written")
    for n in (1, 2, 5):
        tail = _decode(new, codes[:, -(n + reach) :])[:, -n:]
        if np.abs(tail - whole[:, -n:]).max() > 1e-5:
            raise SystemExit(f"the last {n} + {reach} codes do not give the newest {n} frames")
    path.write_bytes(new)
    sha = hashlib.sha256(new).hexdigest()
    meta.update(decoder_sha256=sha, decoder_reach_frames=reach)
    meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    for folder in args.generators:
        gen_path = folder / "body_generator.json"
        gen = json.loads(gen_path.read_text())
        gen["vqvae"]["decoder_sha256"] = sha
        gen_path.write_text(json.dumps(gen, indent=1) + "\n")
    print(f"{path}: time axis dynamic, reach {reach} codes, sha256 {sha[:12]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
