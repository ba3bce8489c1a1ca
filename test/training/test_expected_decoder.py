"""The expected-code decoder derived from the committed VQ-VAE decoder: one-hot distributions
decode to the codes' bodies, mixtures to the decoding of the mixed embedding, and the committed
file is the one the derivation gives."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")
import onnxruntime as ort

from dsposer_ros.training.expected_decoder import (
    EXPECTED_DECODER_NAME,
    check_expected_decoder,
    expected_decoder_graph,
)

VQVAE = Path(__file__).resolve().parents[2] / "models" / "body_vqvae"


def _session(model: bytes) -> ort.InferenceSession:
    return ort.InferenceSession(model, providers=["CPUExecutionProvider"])


def test_the_committed_expected_decoder_is_the_derived_graph() -> None:
    meta = json.loads((VQVAE / "body_vqvae.json").read_text())
    decoder = (VQVAE / meta["decoder_file"]).read_bytes()
    derived = expected_decoder_graph(decoder)
    committed = (VQVAE / EXPECTED_DECODER_NAME).read_bytes()
    assert meta["expected_decoder_file"] == EXPECTED_DECODER_NAME
    assert hashlib.sha256(committed).hexdigest() == meta["expected_decoder_sha256"]
    assert derived == committed
    err = check_expected_decoder(decoder, derived, meta["codebook_size"], meta["tokens"])
    assert err < 1e-4


def test_distributions_decode_as_their_expected_embedding() -> None:
    import onnx
    from onnx import numpy_helper

    meta = json.loads((VQVAE / "body_vqvae.json").read_text())
    decoder = (VQVAE / meta["decoder_file"]).read_bytes()
    graph = onnx.load_from_string(decoder).graph
    codebook = numpy_helper.to_array(next(i for i in graph.initializer if "codebook" in i.name))
    expected = _session(expected_decoder_graph(decoder))
    rng = np.random.default_rng(0)
    probs = rng.dirichlet(np.full(codebook.shape[0], 0.05), size=(3, 15)).astype(np.float32)
    body = expected.run(None, {"code_probs": probs})[0]
    assert body.shape == (3, 15, 132)  # the decoder's dynamic time axis is kept
    # the same as the hard decoder's layers on the mixed embedding: the codebook rows' mixture
    # decoded through a graph whose lookup table is replaced by that mixture, one row per frame
    mixed = probs.reshape(-1, codebook.shape[0]) @ codebook  # (45, 64)
    model = onnx.load_from_string(decoder)
    table = next(i for i in model.graph.initializer if "codebook" in i.name)
    table.CopyFrom(numpy_helper.from_array(mixed.astype(np.float32), table.name))
    rows = np.arange(45, dtype=np.int64).reshape(3, 15)
    via_table = _session(model.SerializeToString()).run(None, {"codes": rows})[0]
    np.testing.assert_allclose(body, via_table, atol=1e-5)
    # a sure distribution is its code
    codes = rng.integers(0, codebook.shape[0], (2, 15))
    hard = _session(decoder).run(None, {"codes": codes})[0]
    onehot = np.eye(codebook.shape[0], dtype=np.float32)[codes]
    np.testing.assert_allclose(expected.run(None, {"code_probs": onehot})[0], hard, atol=1e-5)


def test_a_graph_without_a_codebook_lookup_is_refused() -> None:
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("codes", TensorProto.INT64, ["batch", "time"])
    y = helper.make_tensor_value_info("body", TensorProto.INT64, ["batch", "time"])
    graph = helper.make_graph([helper.make_node("Identity", ["codes"], ["body"])], "g", [x], [y])
    with pytest.raises(ValueError, match="codebook lookup"):
        expected_decoder_graph(onnx.helper.make_model(graph).SerializeToString())
