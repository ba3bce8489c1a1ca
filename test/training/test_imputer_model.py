"""MAE ensemble: attention masking, beta-NLL, uncertainty decomposition, members."""

from __future__ import annotations

import math

import pytest
import torch

from dsposer_ros.training.imputer_model import (
    HandImputer,
    ImputerConfig,
    beta_nll_loss,
    decompose_uncertainty,
)


def tiny(hand_dim: int = 9, members: int = 3) -> HandImputer:
    cfg = ImputerConfig(window=10, hand_dim=hand_dim, n_members=members, d_model=16, n_heads=2,
                        n_enc_layers=2, d_dec=16, n_dec_layers=1)
    return HandImputer(cfg).eval()


def inputs(b: int = 4, t: int = 10, d: int = 9, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    head = torch.randn(b, t, 18, generator=g)
    hands = torch.randn(b, t, 2, d, generator=g)
    vis = torch.rand(b, t, 2, generator=g) < 0.4
    vis[0] = False  # a window with no visible hand at all
    return head, hands, vis


@pytest.mark.parametrize("hand_dim", [9, 3])
def test_invisible_hand_inputs_cannot_change_outputs(hand_dim: int) -> None:
    model = tiny(hand_dim)
    head, hands, vis = inputs(d=hand_dim)
    changed = hands.clone()
    changed[~vis] = 1e3 * torch.randn_like(changed[~vis])
    with torch.no_grad():
        ref = model(head, hands, vis)
        new = model(head, changed, vis)
        leak = model(head, changed, vis, use_attention_mask=False)
        base = model(head, hands, vis, use_attention_mask=False)
    for a, b in zip(ref, new, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)  # bit-identical
    # without the mask the same change does leak: the test can fail
    assert (leak[0] - base[0]).abs().max() > 1e-5


def test_visible_hand_inputs_do_change_outputs() -> None:
    model = tiny()
    head, hands, vis = inputs()
    changed = hands.clone()
    changed[vis] += 1.0
    with torch.no_grad():
        assert (model(head, hands, vis)[0] - model(head, changed, vis)[0]).abs().max() > 1e-4


def test_output_shapes_variance_floor_and_member_independence() -> None:
    model = tiny(members=3)
    head, hands, vis = inputs()
    with torch.no_grad():
        mean, var = model(head, hands, vis)
    assert mean.shape == var.shape == (3, 4, 10, 2, 9)
    assert float(var.min()) >= model.cfg.var_floor
    # members are initialised differently, so their predictions differ
    assert (mean[0] - mean[1]).abs().max() > 1e-4
    # a leading member dimension gives each member its own batch: member 2's output depends
    # only on member 2's input
    h3, g3, v3 = (x.unsqueeze(0).repeat(3, *([1] * x.dim())) for x in (head, hands, vis))
    h3[0] += 5.0
    with torch.no_grad():
        m3, _ = model(h3, g3, v3)
    torch.testing.assert_close(m3[2], mean[2], rtol=0, atol=1e-5)
    assert (m3[0] - mean[0]).abs().max() > 1e-5


def test_beta_nll_known_answers() -> None:
    mean, target = torch.tensor([0.0, 0.0]), torch.tensor([1.0, 2.0])
    var = torch.tensor([1.0, 4.0])
    nll = torch.tensor([0.5, 0.5 * math.log(4.0) + 0.5])  # log var / 2 + err^2 / (2 var)
    assert torch.allclose(beta_nll_loss(mean, var, target, beta=0.0), nll.mean())
    weighted = beta_nll_loss(mean, var, target, torch.tensor([0.0, 1.0]), beta=0.0)
    assert torch.allclose(weighted, nll[1])
    # beta = 0.5 scales each element by sg(var^0.5): value x [1, 2], gradient too, no grad to it
    assert torch.allclose(beta_nll_loss(mean, var, target, beta=0.5),
                          (nll * torch.tensor([1.0, 2.0])).mean())
    mu = torch.zeros(2, requires_grad=True)
    beta_nll_loss(mu, var, target, beta=0.5).backward()
    # d/dmu = var^beta * (mu - y) / var / n
    assert torch.allclose(mu.grad, torch.tensor([1.0 * -1.0 / 1.0, 2.0 * -2.0 / 4.0]) / 2)


def test_uncertainty_decomposition_known_answer() -> None:
    means = torch.tensor([[1.0], [3.0]])  # two members
    variances = torch.tensor([[0.5], [1.5]])
    mean, ale, epi = decompose_uncertainty(means, variances)
    assert torch.allclose(mean, torch.tensor([2.0]))
    assert torch.allclose(ale, torch.tensor([1.0]))  # mean of variances
    assert torch.allclose(epi, torch.tensor([1.0]))  # population variance of means
