"""The body decoder on code distributions: decode the expected code embedding of a window.

    python -m dsposer_ros.training.expected_decoder models/body_vqvae models/body_generator

A live window's body is the mean of S decoded samples, each a draw of codes from the denoiser's
distributions; its flicker from window to window falls only as 1 / sqrt(S). The decoder's first
operation looks up each code's embedding in the codebook, so it can as well take a distribution
over the codes and look up the expected embedding, sum_k p_k e_k: one decoding that stands for
all samples, with no draw in it. This derives that graph from an exported decoder (the lookup
Gather(codebook, codes) becomes MatMul(code_probs, codebook), nothing else changes), checks that
one-hot distributions decode to the codes' bodies, writes it beside the decoder as
EXPECTED_DECODER_NAME and records its file and sha256 in the VQ-VAE's and the generators' JSON.
export_vqvae writes it with every export.

Graph I/O: code_probs (B, T', K) float32 -> body (B, T, 132) float32 (time axis as the decoder's).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path
from typing import Final

import numpy as np

EXPECTED_DECODER_NAME: Final = "body_decoder_expected.onnx"
INPUT_NAME: Final = "code_probs"


def expected_decoder_graph(decoder: bytes) -> bytes:
    """The decoder graph with its codebook lookup turned into an expectation over the codes."""
    import onnx
    from onnx import TensorProto, helper

    model = onnx.load_from_string(decoder)
    graph = model.graph
    codes = graph.input[0]
    lookups = [n for n in graph.node if n.op_type == "Gather" and codes.name in n.input]
    if len(lookups) != 1 or lookups[0].input[1] != codes.name:
        raise ValueError("the decoder does not start with one codebook lookup of its codes")
    lookup = lookups[0]
    codebook = next(i for i in graph.initializer if i.name == lookup.input[0])
    dims = [d.dim_param or d.dim_value for d in codes.type.tensor_type.shape.dim]
    matmul = helper.make_node("MatMul", [INPUT_NAME, codebook.name], list(lookup.output),
                              name="expected_embedding")  # fmt: skip
    index = list(graph.node).index(lookup)
    graph.node.remove(lookup)
    graph.node.insert(index, matmul)
    graph.input.remove(codes)
    probs = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [*dims, codebook.dims[0]])
    graph.input.insert(0, probs)
    del graph.value_info[:]
    onnx.checker.check_model(model)
    return model.SerializeToString()


def check_expected_decoder(decoder: bytes, expected: bytes, codebook_size: int, tokens: int,
                           tol: float = 1e-4) -> float:  # fmt: skip
    """Max |difference| between decoding codes and decoding their one-hot distributions."""
    import onnxruntime as ort

    opts = {"providers": ["CPUExecutionProvider"]}
    codes = np.random.default_rng(0).integers(0, codebook_size, (16, tokens))
    hard = ort.InferenceSession(decoder, **opts).run(None, {"codes": codes})[0]
    onehot = np.eye(codebook_size, dtype=np.float32)[codes]
    soft = ort.InferenceSession(expected, **opts).run(None, {INPUT_NAME: onehot})[0]
    err = float(np.abs(soft - hard).max())
    if err > tol:
        raise ValueError(f"one-hot distributions decode {err:.2g} away from their codes")
    return err


def write_expected_decoder(vqvae: Path, meta: dict) -> dict:
    """Derive, check and write the expected-code decoder of the VQ-VAE in folder vqvae; -> the
    JSON keys to add (expected_decoder_file, expected_decoder_sha256)."""
    decoder = (vqvae / meta["decoder_file"]).read_bytes()
    expected = expected_decoder_graph(decoder)
    check_expected_decoder(decoder, expected, int(meta["codebook_size"]), int(meta["tokens"]))
    (vqvae / EXPECTED_DECODER_NAME).write_bytes(expected)
    return {
        "expected_decoder_file": EXPECTED_DECODER_NAME,
        "expected_decoder_sha256": hashlib.sha256(expected).hexdigest(),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("vqvae", type=Path)
    p.add_argument("generators", type=Path, nargs="*", help="generator folders using it")
    args = p.parse_args(argv)
    meta_path = args.vqvae / "body_vqvae.json"
    meta = json.loads(meta_path.read_text())
    keys = write_expected_decoder(args.vqvae, meta)
    meta.update(keys)
    meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    for folder in args.generators:
        gen_path = folder / "body_generator.json"
        gen = json.loads(gen_path.read_text())
        gen["vqvae"].update(keys)
        gen_path.write_text(json.dumps(gen, indent=1) + "\n")
    sha = keys["expected_decoder_sha256"]
    print(f"wrote {args.vqvae / EXPECTED_DECODER_NAME} (sha256 {sha[:12]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
