"""The denoising transformer of the body generator (DSPoser Sec. 3.3): p(z0 | z_t, y) over the
VQ-VAE codes, one token per frame.

Input per frame: the noised code z_t (K codes + [MASK]) embedded, concatenated with the embedded
condition y (inference.body_condition, normalised by training mean / std held in the graph),
projected to the model width, plus a learned position embedding. Each block is pre-norm attention
+ MLP with adaptive layer norm on the diffusion step (shift, scale and gate per sub-layer, from an
embedding of t). Output: log-probabilities over the K codes.

The forward corruption (mask-and-replace) follows inference.discrete_diffusion.MaskReplaceSchedule;
forward_noise here is its torch mirror (tested against it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from dsposer_ros.inference.body_condition import COND_DIM
from dsposer_ros.inference.discrete_diffusion import MaskReplaceSchedule

MIN_COND_STD = 0.01  # floor of the condition normalisation (present flags can be constant)


@dataclass(frozen=True)
class DiffusionConfig:
    window: int = 40
    codebook_size: int = 512
    num_steps: int = 100
    gamma_end: float = 0.9
    width: int = 128
    layers: int = 4
    heads: int = 4
    mlp_ratio: int = 2
    token_dim: int = 64
    cond_dim_embed: int = 64
    dropout: float = 0.1
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def schedule(self) -> MaskReplaceSchedule:
        return MaskReplaceSchedule(self.num_steps, self.codebook_size, self.gamma_end)


class AdaBlock(nn.Module):
    """Pre-norm transformer block; the step embedding sets each norm's shift / scale and gates."""

    def __init__(self, width: int, heads: int, mlp_ratio: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(mlp_ratio * width, width),
        )
        self.modulation = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.modulation.weight)
        nn.init.zeros_(self.modulation.bias)

    def forward(self, x: Tensor, step_emb: Tensor) -> Tensor:
        mod = self.modulation(step_emb).unsqueeze(1)  # (B, 1, 6W)
        sh1, sc1, g1, sh2, sc2, g2 = mod.chunk(6, dim=-1)
        h = self.norm1(x) * (1 + sc1) + sh1
        h, _ = self.attn(h, h, h, need_weights=False)
        x = x + (1 + g1) * h
        h = self.norm2(x) * (1 + sc2) + sh2
        return x + (1 + g2) * self.mlp(h)


class BodyDenoiser(nn.Module):
    """log p(z0 | z_t, y): tokens (B, T) int64, step (B,) int64, cond (B, T, 62) -> (B, T, K)."""

    def __init__(self, cfg: DiffusionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        w = cfg.width
        self.register_buffer("cond_mean", torch.zeros(COND_DIM))
        self.register_buffer("cond_std", torch.ones(COND_DIM))
        self.token_embed = nn.Embedding(cfg.codebook_size + 1, cfg.token_dim)
        self.cond_embed = nn.Linear(COND_DIM, cfg.cond_dim_embed)
        self.input = nn.Linear(cfg.token_dim + cfg.cond_dim_embed, w)
        self.position = nn.Parameter(0.02 * torch.randn(1, cfg.window, w))
        self.step_embed = nn.Sequential(
            nn.Embedding(cfg.num_steps + 1, w), nn.SiLU(), nn.Linear(w, w), nn.SiLU()
        )
        self.blocks = nn.ModuleList(
            AdaBlock(w, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.layers)
        )
        self.out_norm = nn.LayerNorm(w)
        self.out = nn.Linear(w, cfg.codebook_size)

    def set_normalisation(self, mean: Tensor, std: Tensor) -> None:
        self.cond_mean.copy_(mean)
        self.cond_std.copy_(std.clamp(min=MIN_COND_STD))

    def forward(self, tokens: Tensor, step: Tensor, cond: Tensor) -> Tensor:
        y = self.cond_embed((cond - self.cond_mean) / self.cond_std)
        x = self.input(torch.cat([self.token_embed(tokens), y], dim=-1))
        x = x + self.position[:, : tokens.shape[1]]
        s = self.step_embed(step)
        for block in self.blocks:
            x = block(x, s)
        return torch.log_softmax(self.out(self.out_norm(x)), dim=-1)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())


def forward_noise(
    z0: Tensor, t: Tensor, schedule: MaskReplaceSchedule, gen: torch.Generator | None = None
) -> Tensor:
    """Draw z_t ~ q(z_t | z0) for codes z0 (B, T) at steps t (B,): the torch mirror of
    MaskReplaceSchedule.sample_forward."""
    frac = (t.double() / schedule.num_steps)[:, None]
    alpha, gamma = 1.0 - frac, schedule.gamma_end * frac
    u = torch.rand(z0.shape, generator=gen, dtype=torch.float64)
    random_code = torch.randint(0, schedule.codebook_size, z0.shape, generator=gen)
    out = torch.where(u < alpha, z0, random_code)
    return torch.where(u >= 1.0 - gamma, torch.full_like(z0, schedule.mask_token), out)
