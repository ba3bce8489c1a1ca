"""Torch and ONNX agree on the whole ensemble (random and synthetic motion windows)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from dsposer_ros.inference.hand_window import (
    CanonicalisationConfig,
    canonical_frame,
    canonicalise_hands,
    canonicalise_head,
    compute_normalisation,
    prepare_model_inputs,
)
from dsposer_ros.training.export_imputer import export_onnx
from dsposer_ros.training.imputer_model import HandImputer, ImputerConfig
from dsposer_ros.training.synthetic import make_windows

ATOL = 1e-4  # absolute, normalised units; measured ~3e-7


@pytest.mark.parametrize("hand_dim", [9, 3])
def test_torch_and_onnx_agree(tmp_path: Path, hand_dim: int) -> None:
    cfg = ImputerConfig(window=16, hand_dim=hand_dim, n_members=3, d_model=32, n_heads=4,
                        n_enc_layers=2, d_dec=32, n_dec_layers=1)
    torch.manual_seed(0)
    model = HandImputer(cfg).eval()
    with torch.no_grad():  # perturb away from the tiny init so outputs are not near zero
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    path = tmp_path / "m.onnx"
    export_onnx(model, path)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    w = make_windows(5, 16, hand_dim, seed=9)
    fr = canonical_frame(w.head)
    norm = compute_normalisation(canonicalise_head(w.head, fr), canonicalise_hands(w.hands, fr))
    head_s, hands_s, _ = prepare_model_inputs(w.head, w.hands, w.visible, norm,
                                              CanonicalisationConfig())
    cases = [
        (rng.normal(size=(1, 16, 18)), rng.normal(size=(1, 16, 2, hand_dim)),
         rng.random((1, 16, 2)) < 0.3),
        (rng.normal(size=(7, 16, 18)), rng.normal(size=(7, 16, 2, hand_dim)),
         rng.random((7, 16, 2)) < 0.1),
        (head_s, hands_s, w.visible),
    ]
    for head, hands, vis in cases:
        head, hands = head.astype(np.float32), hands.astype(np.float32)
        with torch.no_grad():
            mt, vt = model(torch.from_numpy(head), torch.from_numpy(hands), torch.from_numpy(vis))
        mo, vo = sess.run(None, {"head": head, "hands": hands, "visible": vis})
        assert mo.shape == (3, head.shape[0], 16, 2, hand_dim)
        np.testing.assert_allclose(mo, mt.numpy(), rtol=0, atol=ATOL)
        np.testing.assert_allclose(vo, vt.numpy(), rtol=0, atol=ATOL)
