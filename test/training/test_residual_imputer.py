"""Residual imputer: starts at the prior, publishes observations, torch = ONNX, end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from dsposer_ros.inference.hand_window import CanonicalisationConfig
from dsposer_ros.training.export_imputer import RESIDUAL_INPUT_NAMES, export_onnx
from dsposer_ros.training.imputer_data import fit_preparation
from dsposer_ros.training.imputer_model import ImputerConfig
from dsposer_ros.training.residual_imputer import ResidualHandImputer
from dsposer_ros.training.synthetic import make_windows


def tiny(hand_dim: int = 9, **kw: object) -> ResidualHandImputer:
    cfg = ImputerConfig(
        window=16,
        hand_dim=hand_dim,
        n_members=3,
        d_model=32,
        n_heads=4,
        n_enc_layers=1,
        d_dec=32,
        n_dec_layers=1,
        residual=True,
        head_context=16,
        obs_var=(2e-3,) * hand_dim,
        **kw,
    )
    torch.manual_seed(0)
    return ResidualHandImputer(cfg).eval()


def batch(hand_dim: int = 9, n: int = 5):
    w = make_windows(n, 16, hand_dim, seed=9)
    vis = np.random.default_rng(0).random((n, 16, 2)) < 0.4
    prep = fit_preparation(w.head, w.hands, CanonicalisationConfig())
    return prep.batch(w.head, w.hands, vis)


def test_untrained_model_publishes_the_prior_and_observations() -> None:
    model, x = tiny(), batch()
    mean, var = model(x.head, x.hands, x.visible, x.prior, x.gap)
    assert mean.shape == var.shape == (3, 5, 16, 2, 9)
    vis = x.visible[None, ..., None].expand_as(mean)
    torch.testing.assert_close(mean[vis], x.hands[None].expand_as(mean)[vis])
    torch.testing.assert_close(mean[~vis], x.prior[None].expand_as(mean)[~vis])
    assert torch.allclose(var[vis], torch.tensor(2e-3))
    assert (var[~vis] > 1e-4).all()


def test_observed_frames_follow_the_observation_after_any_weights() -> None:
    model, x = tiny(), batch()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    mean, _ = model(x.head, x.hands, x.visible, x.prior, x.gap)
    vis = x.visible[None, ..., None].expand_as(mean)
    torch.testing.assert_close(mean[vis], x.hands[None].expand_as(mean)[vis])
    assert not torch.allclose(mean[~vis], x.prior[None].expand_as(mean)[~vis])
    # invisible hand values never matter
    noisy = torch.where(x.visible[..., None], x.hands, torch.randn_like(x.hands) * 5)
    again, _ = model(x.head, noisy, x.visible, x.prior, x.gap)
    torch.testing.assert_close(again, mean)


def test_needs_prior_and_gap() -> None:
    x = batch()
    with pytest.raises(ValueError, match="prior and gap"):
        tiny()(x.head, x.hands, x.visible)


@pytest.mark.parametrize("hand_dim", [9, 3])
def test_torch_and_onnx_agree(tmp_path: Path, hand_dim: int) -> None:
    model, x = tiny(hand_dim), batch(hand_dim)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    export_onnx(model, tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == RESIDUAL_INPUT_NAMES
    feed = {
        "head": x.head.numpy(),
        "hands": x.hands.numpy(),
        "visible": x.visible.numpy(),
        "prior": x.prior.numpy(),
        "gap": x.gap.numpy(),
    }
    mo, vo = sess.run(None, feed)
    with torch.no_grad():
        mt, vt = model(x.head, x.hands, x.visible, x.prior, x.gap)
    np.testing.assert_allclose(mo, mt.numpy(), atol=1e-4)
    np.testing.assert_allclose(vo, vt.numpy(), atol=1e-4)


def test_gate_keeps_interpolation_next_to_observations() -> None:
    """With a very long gate, anchored hands publish the prior (interpolation); a hand never
    seen in the window gets the full residual."""
    model, x = tiny(), batch()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
        model.log_tau.fill_(20.0)
    mean, _ = model(x.head, x.hands, x.visible, x.prior, x.gap)
    anchored = x.visible.any(1, keepdim=True) & ~x.visible  # (B, T, 2)
    sel = anchored[None, ..., None].expand_as(mean)
    torch.testing.assert_close(mean[sel], x.prior[None].expand_as(mean)[sel])
    never = ~x.visible.any(1, keepdim=True).expand_as(x.visible)
    if never.any():
        sel = never[None, ..., None].expand_as(mean)
        assert not torch.allclose(mean[sel], x.prior[None].expand_as(mean)[sel])
