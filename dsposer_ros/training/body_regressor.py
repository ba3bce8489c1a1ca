"""The deterministic body baseline (AvatarPoser-style): a small transformer encoder over the frames
of a window regressing the body vector of every frame from its condition vector.

    cond (B, T, 62) inference.body_condition layout -> body (B, T, 132) data.body_repr layout

The same inputs as the diffusion generator (head + guided imputed hands, body_condition); the same
losses as the VQ-VAE (body_vqvae.reconstruction_losses: 6D L1, FK joint positions with the head on
the headset, velocity, acceleration). Normalisation of the conditions and of the body vectors are
buffers, so the model (and its ONNX graph) takes raw conditions and gives raw body vectors.

Attention is written out (matmul + softmax) rather than nn.MultiheadAttention, whose fused
inference path does not export to ONNX the same way on every torch version.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from dsposer_ros.data.body_repr import BODY_DIM
from dsposer_ros.inference.body_condition import COND_DIM


@dataclass
class RegressorConfig:
    window: int = 40
    cond_dim: int = COND_DIM
    body_dim: int = BODY_DIM
    width: int = 128
    layers: int = 3
    heads: int = 4
    ff: int = 256
    dropout: float = 0.05
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


class SelfAttention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.scale = 1.0 / math.sqrt(width // heads)
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:  # (B, T, C)
        b, t, c = x.shape
        qkv = self.qkv(x).view(b, t, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)
        att = torch.softmax((q @ k.transpose(-1, -2)) * self.scale, dim=-1)
        y = (self.drop(att) @ v).transpose(1, 2).reshape(b, t, c)
        return self.out(y)


class Block(nn.Module):
    """Pre-norm transformer encoder layer."""

    def __init__(self, cfg: RegressorConfig) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(cfg.width)
        self.att = SelfAttention(cfg.width, cfg.heads, cfg.dropout)
        self.norm2 = nn.LayerNorm(cfg.width)
        self.ff = nn.Sequential(
            nn.Linear(cfg.width, cfg.ff),
            nn.GELU(),
            nn.Linear(cfg.ff, cfg.width),
        )
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.drop(self.att(self.norm1(x)))
        return x + self.drop(self.ff(self.norm2(x)))


class BodyRegressor(nn.Module):
    def __init__(self, cfg: RegressorConfig, extra_inputs: int = 0) -> None:
        """extra_inputs: per-frame inputs beside the conditions (the refiner's body vector)."""
        super().__init__()
        self.cfg = cfg
        self.register_buffer("cond_mean", torch.zeros(cfg.cond_dim))
        self.register_buffer("cond_std", torch.ones(cfg.cond_dim))
        self.register_buffer("body_mean", torch.zeros(cfg.body_dim))
        self.register_buffer("body_std", torch.ones(cfg.body_dim))
        self.embed = nn.Linear(cfg.cond_dim + extra_inputs, cfg.width)
        self.position = nn.Parameter(torch.zeros(1, cfg.window, cfg.width))
        nn.init.normal_(self.position, std=0.02)
        self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(cfg.width)
        self.head = nn.Linear(cfg.width, cfg.body_dim)
        nn.init.zeros_(self.head.weight)  # starts at the mean body
        nn.init.zeros_(self.head.bias)

    def set_normalisation(
        self, cond_mean: Tensor, cond_std: Tensor, body_mean: Tensor, body_std: Tensor
    ) -> None:
        self.cond_mean.copy_(cond_mean)
        self.cond_std.copy_(cond_std)
        self.body_mean.copy_(body_mean)
        self.body_std.copy_(body_std)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def forward(self, cond: Tensor) -> Tensor:
        """Raw conditions (B, T, 62) -> raw body vectors (B, T, 132); T = cfg.window."""
        x = self.embed((cond - self.cond_mean) / self.cond_std) + self.position
        for block in self.blocks:
            x = block(x)
        return self.head(self.norm(x)) * self.body_std + self.body_mean
