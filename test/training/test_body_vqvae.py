"""The body VQ-VAE: torch FK agrees with numpy, the quantiser snaps to its codebook and keeps
codes alive, the model round-trips shapes and its losses vanish on a perfect reconstruction; a
decoded frame depends on exactly decoder_reach earlier codes."""

from __future__ import annotations

import numpy as np
import torch

from dsposer_ros.data.body_repr import decode_body, encode_body
from dsposer_ros.training.body_data import synthetic_takes
from dsposer_ros.training.body_vqvae import (
    BodyVQVAE,
    EMAQuantiser,
    LossWeights,
    VQVAEConfig,
    decoder_reach,
    forward_kinematics,
    reconstruction_losses,
)


def _body() -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    takes = synthetic_takes(2, 40, seed=2)
    w = encode_body(
        np.stack([t[1] for t in takes]),
        np.stack([t[2] for t in takes]),
        np.stack([t[3] for t in takes]),
    )
    pos, _ = decode_body(w.body, w.offsets_m)  # canonical axes, pelvis at the origin
    return torch.from_numpy(w.body), torch.from_numpy(w.offsets_m).float(), pos - pos[..., 15:16, :]


def test_torch_fk_matches_numpy() -> None:
    body, offsets, pos = _body()
    np.testing.assert_allclose(forward_kinematics(body, offsets).numpy(), pos, atol=1e-5)


def test_losses_vanish_on_a_perfect_reconstruction() -> None:
    body, offsets, _ = _body()
    terms = reconstruction_losses(body, body, offsets, LossWeights())
    assert float(terms["total"]) == 0.0
    # turning the pelvis (joint 0) turns the whole body about the head: positions change
    moved = body.clone()
    moved[..., 0:6] = torch.tensor([0.0, 1.0, 0.0, -1.0, 0.0, 0.0])  # 90 deg about z
    terms = reconstruction_losses(moved, body, offsets, LossWeights())
    assert float(terms["position"]) > 0.05 and float(terms["rotation"]) > 0
    # a whole-window constant error has no velocity or acceleration error
    rot = moved.clone()
    rot[:] = moved[:, :1]
    still = body.clone()
    still[:] = body[:, :1]
    terms = reconstruction_losses(rot, still, offsets, LossWeights())
    assert float(terms["velocity"]) < 1e-6 and float(terms["acceleration"]) < 1e-6


def test_quantiser_snaps_to_codes_and_resets_dead_ones() -> None:
    q = EMAQuantiser(codebook_size=8, code_dim=4, decay=0.5)
    g = torch.Generator().manual_seed(0)
    z = torch.randn(3, 4, 10, generator=g)
    q.train()
    zq, idx, commit, perplexity = q(z, g)
    assert bool(q.initialised) and idx.shape == (3, 10)
    assert 1.0 <= float(perplexity) <= 8.0 and float(commit) >= 0
    # forward values are codebook rows; gradients pass straight through to z
    flat = zq.permute(0, 2, 1).reshape(-1, 4)
    # exact distances: the matmul form cdist picks for larger inputs loses ~1e-3 to rounding
    # on some CPUs (sqrt of a difference of squares near 0)
    dist = torch.cdist(flat, q.codebook, compute_mode="donot_use_mm_for_euclid_dist")
    assert dist.min(dim=1).values.max() < 1e-5
    # codes unused for a few steps (count below 1) are moved onto encoder outputs
    q.code_count[:] = 0.0
    q(z + 100.0, g)
    assert (q.codebook > 50).all()


def test_model_shapes_encode_decode() -> None:
    body, _, _ = _body()
    cfg = VQVAEConfig(width=16, code_dim=8, codebook_size=16, depth=1)
    model = BodyVQVAE(cfg)
    rec, idx, _, _ = model(body)
    assert rec.shape == body.shape and idx.shape == (2, cfg.tokens) == (2, 40)
    model.eval()
    codes = model.encode(body)
    rec_eval, idx_eval, _, _ = model(body)
    assert torch.equal(codes, idx_eval)
    torch.testing.assert_close(model.decode(codes), rec_eval)
    down = BodyVQVAE(VQVAEConfig(width=16, code_dim=8, codebook_size=16, depth=1, stride=2))
    assert down.encode(body).shape == (2, 10) and down.decode(down.encode(body)).shape == body.shape


def test_a_decoded_frame_reaches_back_exactly_decoder_reach_codes() -> None:
    for depth, growth in ((2, 3), (1, 2), (3, 2)):
        cfg = VQVAEConfig(
            width=32, code_dim=4, codebook_size=8, depth=depth, dilation_growth=growth
        )
        torch.manual_seed(depth)
        model = BodyVQVAE(cfg).eval()
        model.quantiser.codebook.copy_(torch.randn(8, 4))  # it starts at zero (EMA-filled)
        reach = decoder_reach(cfg)
        codes = torch.randint(0, 8, (1, 40))
        with torch.no_grad():
            last = model.decode(codes)[0, -1]
            for back, changes in ((reach, True), (reach + 1, False)):
                moved = codes.clone()
                moved[0, -1 - back] = (moved[0, -1 - back] + 1) % 8
                assert changes == (not torch.equal(model.decode(moved)[0, -1], last)), back
            # so the last n + reach codes decode the newest n frames as the whole window does
            torch.testing.assert_close(
                model.decode(codes[:, -(3 + reach) :])[0, -3:], model.decode(codes)[0, -3:]
            )
    assert decoder_reach(VQVAEConfig(stride=2)) is None
