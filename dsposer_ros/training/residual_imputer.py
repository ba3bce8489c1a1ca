"""Residual hand imputer ensemble: a learned correction of a training-free prior.

The prior (inference.hand_prior) is linear interpolation between the hand's observations where it
was seen in the window, else the head-relative mean. Per frame one token carries the head's 18-D
feature and, per hand, [observation (zero when unseen), prior, gap to the nearest observation];
a transformer over the T frame tokens (plus an MLP over the whole head window, added to every
token) predicts per hand and dimension a residual and a variance:

    mean = prior + g(d) residual     on frames where the hand was not seen, d = frames to the
                                      nearest observation (T where there is none),
                                      g(d) = 1 - exp(-d / tau), tau learnt per member
    mean = observation, var = obs_var on frames where it was seen (the published mean follows
                                      what the headset saw; obs_var is the observation's noise)

So next to observations the model starts from interpolation, far from them from the head, and it
never drifts off an observation. The gate g makes "next to an observation, interpolation" the
default the network has to argue against (without it, a model trained for a CPU budget applied
head-driven corrections of ~6 cm even one frame from an observation, worse than interpolating).
One token per frame (not per part, as the MAE) makes attention 9x and the MLPs 3x cheaper, which
buys training steps on a CPU.
All tensors carry the member dimension M first: (M, B, T, C).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from dsposer_ros.training.imputer_model import (
    Block,
    GroupedLayerNorm,
    GroupedLinear,
    HandImputer,
    ImputerConfig,
    sinusoidal_encoding,
)

GATE_TAU_FRAMES = 3.0  # initial decay length of the residual gate


class ResidualHandImputer(nn.Module):
    """M-member residual imputer. Inputs normalised and canonicalised (hand_window, hand_prior)."""

    def __init__(self, cfg: ImputerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        m, d, hd = cfg.n_members, cfg.d_model, cfg.hand_dim
        token_in = cfg.head_dim + 2 * (2 * hd + cfg.gap_dim)
        self.embed = GroupedLinear(m, token_in, d)
        if cfg.head_context:
            # a global view of the whole head window: a head-only MLP regresses the hands well
            self.context_in = GroupedLinear(m, cfg.window * cfg.head_dim, cfg.head_context)
            self.context_out = GroupedLinear(m, cfg.head_context, d)
        n_layers = cfg.n_enc_layers + cfg.n_dec_layers
        self.blocks = nn.ModuleList(
            Block(m, d, cfg.n_heads, cfg.mlp_ratio) for _ in range(n_layers)
        )
        self.norm = GroupedLayerNorm(m, d)
        self.head_mean = GroupedLinear(m, d, 2 * hd)
        self.head_var = GroupedLinear(m, d, 2 * hd)
        self.register_buffer("pe", sinusoidal_encoding(cfg.window, d), persistent=False)
        obs_var = torch.tensor(list(cfg.obs_var) or [1e-4] * hd, dtype=torch.float32)
        self.register_buffer("obs_var", obs_var, persistent=False)
        self.log_tau = nn.Parameter(torch.full((m,), math.log(GATE_TAU_FRAMES)))
        self._init_members(cfg.seed)

    def _init_members(self, seed: int) -> None:
        """Own generator per member; Xavier for input embeddings (as HandImputer); the residual
        head starts at zero, so an untrained model publishes the prior."""
        embeds = {"embed.weight", "context_in.weight"}
        for i in range(self.cfg.n_members):
            g = torch.Generator().manual_seed(seed * 1000 + i)
            for name, p in self.named_parameters():
                with torch.no_grad():
                    if name in embeds:
                        bound = (6.0 / (p.shape[1] + p.shape[2])) ** 0.5
                        p[i].copy_((torch.rand(p[i].shape, generator=g) * 2 - 1) * bound)
                    elif name.endswith("weight") and p.dim() == 3:
                        p[i].copy_(torch.randn(p[i].shape, generator=g) * 0.02)
        with torch.no_grad():
            self.head_mean.weight.zero_()

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def forward(
        self,
        head: Tensor,
        hands: Tensor,
        visible: Tensor,
        prior: Tensor | None = None,
        gap: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """head (B, T, 18), hands / prior (B, T, 2, D), visible (B, T, 2) bool, gap (B, T, 2, G);
        each optionally with a leading M. Returns mean, var (M, B, T, 2, D), normalised canonical.
        Values of hands where visible is False are ignored."""
        if prior is None or gap is None:
            raise ValueError("the residual imputer needs prior and gap inputs")
        m = self.cfg.n_members
        if head.dim() == 3:
            head, hands, visible, prior, gap = (
                v.unsqueeze(0).expand(m, *v.shape) for v in (head, hands, visible, prior, gap)
            )
        mm, b, t = head.shape[:3]
        d = self.cfg.hand_dim
        vis = visible[..., None]  # (M, B, T, 2, 1)
        obs = torch.where(vis, hands, torch.zeros_like(hands))
        per_hand = torch.cat([obs, prior, gap], dim=-1).flatten(3)  # (M, B, T, 2 (2D + G))
        x = self.embed(torch.cat([head, per_hand], dim=-1)) + self.pe[:t]  # (M, B, T, d)
        if self.cfg.head_context:
            ctx = F.gelu(self.context_in(head.flatten(2)))  # (M, B, hidden)
            x = x + self.context_out(ctx)[:, :, None, :]
        for blk in self.blocks:
            x = blk(x, None)
        x = self.norm(x)
        resid = self.head_mean(x).reshape(mm, b, t, 2, d)
        nearest = t * torch.minimum(gap[..., 1], gap[..., 2])  # (M, B, T, 2) frames
        tau = self.log_tau.exp().view(-1, *([1] * (nearest.dim() - 1)))
        resid = resid * (1 - torch.exp(-nearest / tau))[..., None]
        var = (F.softplus(self.head_var(x)) + self.cfg.var_floor).reshape(mm, b, t, 2, d)
        mean = torch.where(vis, hands, prior + resid)
        var = torch.where(vis, self.obs_var.expand_as(var), var)
        return mean, var


def build_imputer(cfg: ImputerConfig) -> HandImputer | ResidualHandImputer:
    """The model a config describes (residual or the paper's MAE)."""
    return ResidualHandImputer(cfg) if cfg.residual else HandImputer(cfg)
