"""The committed models/body_vqvae loads in onnxruntime, matches its JSON and reconstructs real
bodies (the last check is skipped without the Bandai data)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.evaluation.body_metrics import mpjpe_cm
from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec, reconstruct

MODEL = Path(__file__).resolve().parents[2] / "models" / "body_vqvae"


@pytest.fixture(scope="module")
def codec() -> OnnxBodyCodec:
    if not (MODEL / "body_vqvae.json").exists():
        pytest.skip("models/body_vqvae not present")
    return OnnxBodyCodec(MODEL, threads=1)


def test_metadata_describes_the_files(codec: OnnxBodyCodec) -> None:
    meta = codec.meta
    for key in ("encoder", "decoder"):
        data = (MODEL / meta[f"{key}_file"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == meta[f"{key}_sha256"]
    assert meta["window"] == meta["tokens"] == 40 and meta["body_dim"] == 132
    assert meta["parity"]["codes_equal_fraction"] >= 0.999
    assert meta["parity"]["max_abs_decoded"] < 1e-4
    assert (MODEL / "model_card.md").exists()
    assert json.loads((MODEL / "metrics.json").read_text())["rows"]


def test_decodes_any_codes_to_valid_rotations(codec: OnnxBodyCodec) -> None:
    codes = np.random.default_rng(0).integers(0, codec.meta["codebook_size"], (2, 40))
    body = codec.decode(codes)
    assert body.shape == (2, 40, 132) and np.isfinite(body).all()


def test_reconstructs_real_test_windows(codec: OnnxBodyCodec) -> None:
    try:
        from dsposer_ros.data.windows import load_windows

        w = load_windows("test")
    except Exception as err:  # data or cache not available on this machine
        pytest.skip(f"Bandai windows not available: {err}")
    sel = np.arange(0, len(w), max(1, len(w) // 200))
    pos, _, _ = reconstruct(codec, w.joints[sel], w.joint_rot6d[sel], w.head[sel])
    assert float(mpjpe_cm(pos, w.joints[sel]).mean()) < 3.0
