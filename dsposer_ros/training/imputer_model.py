"""Uncertainty-aware MAE ensemble for hand trajectory imputation (DSPoser Sec. 3.2).

One token per (frame, part): head, left hand, right hand -> 3 * T tokens. The encoder never
attends to invisible hand tokens (attention masking, so visible counts may vary per window); the
decoder sees the encoded tokens with invisible hand tokens replaced by a learned mask token and
predicts, per hand token, a Gaussian mean and variance. M differently initialised members are held
as *grouped* weights (leading member dimension on every parameter), so one forward pass - and one
ONNX graph - runs the whole ensemble with batched matmuls. Members share no parameters.

Reads top to bottom: grouped layers, attention, block, the model last.
All tensors carry the member dimension M first: (M, B, L, C).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

HEAD_DIM = 18
NUM_PARTS = 3  # head, left hand, right hand


@dataclass
class ImputerConfig:
    window: int = 40  # T_w frames
    hand_dim: int = 9  # D: 9 = position + 6D rotation, 3 = wrist position
    head_dim: int = HEAD_DIM
    n_members: int = 4  # M ensemble members
    d_model: int = 64
    n_heads: int = 4
    n_enc_layers: int = 3
    d_dec: int = 64
    n_dec_layers: int = 2
    mlp_ratio: int = 4
    var_floor: float = 1e-4  # floor of predicted variance (normalised units)
    seed: int = 0  # base seed of member initialisation
    # Residual formulation (training.residual_imputer, format 2): one token per frame, the mean
    # is a training-free prior + a learned residual, and observed frames publish the observation
    # with variance obs_var (per dimension, normalised units). False = the paper's MAE above.
    residual: bool = False
    gap_dim: int = 3
    head_context: int = 0  # hidden width of an MLP over the whole head window (0 = none)
    obs_var: tuple[float, ...] = ()

    def to_dict(self) -> dict:
        return asdict(self)


class GroupedLinear(nn.Module):
    """M independent linear layers applied member-wise: (M, ..., C) -> (M, ..., O)."""

    def __init__(self, m: int, c_in: int, c_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(m, c_in, c_out))
        self.bias = nn.Parameter(torch.zeros(m, c_out))
        nn.init.normal_(self.weight, std=0.02)

    def forward(self, x: Tensor) -> Tensor:
        m = self.weight.shape[0]
        extra = x.dim() - 2  # dims between M and C
        w = self.weight.view(m, *([1] * (extra - 1)), *self.weight.shape[1:])
        b = self.bias.view(m, *([1] * extra), self.bias.shape[1])
        return torch.matmul(x, w) + b


class GroupedLayerNorm(nn.Module):
    """LayerNorm over the last dim with member-wise affine parameters."""

    def __init__(self, m: int, c: int) -> None:
        super().__init__()
        self.c = c
        self.weight = nn.Parameter(torch.ones(m, c))
        self.bias = nn.Parameter(torch.zeros(m, c))

    def forward(self, x: Tensor) -> Tensor:
        extra = x.dim() - 2
        shape = (self.weight.shape[0], *([1] * extra), self.weight.shape[1])
        y = F.layer_norm(x, (self.c,), eps=1e-5)
        return y * self.weight.view(shape) + self.bias.view(shape)


class MaskedSelfAttention(nn.Module):
    """Multi-head self-attention; keys where key_keep is False get zero weight."""

    def __init__(self, m: int, d: int, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.scale = 1.0 / math.sqrt(d // n_heads)
        self.qkv = GroupedLinear(m, d, 3 * d)
        self.proj = GroupedLinear(m, d, d)

    def forward(self, x: Tensor, key_bias: Tensor | None) -> Tensor:
        m, b, n, d = x.shape
        h = self.n_heads
        q, k, v = self.qkv(x).split(d, dim=-1)  # each (M, B, L, d)
        q = q.reshape(m, b, n, h, d // h).transpose(2, 3)  # (M, B, H, L, hd)
        k = k.reshape(m, b, n, h, d // h).transpose(2, 3)
        v = v.reshape(m, b, n, h, d // h).transpose(2, 3)
        att = torch.matmul(q, k.transpose(-1, -2)) * self.scale  # (M,B,H,L,L)
        if key_bias is not None:
            att = att + key_bias  # (M or 1, B, 1, 1, L): 0 keep, -1e9 drop
        att = torch.softmax(att, dim=-1)
        y = torch.matmul(att, v).transpose(2, 3).reshape(m, b, n, d)  # (M, B, L, d)
        return self.proj(y)


class Block(nn.Module):
    """Pre-norm transformer block with grouped weights."""

    def __init__(self, m: int, d: int, n_heads: int, mlp_ratio: int) -> None:
        super().__init__()
        self.ln1 = GroupedLayerNorm(m, d)
        self.attn = MaskedSelfAttention(m, d, n_heads)
        self.ln2 = GroupedLayerNorm(m, d)
        self.fc = GroupedLinear(m, d, mlp_ratio * d)
        self.out = GroupedLinear(m, mlp_ratio * d, d)

    def forward(self, x: Tensor, key_bias: Tensor | None) -> Tensor:
        x = x + self.attn(self.ln1(x), key_bias)
        return x + self.out(F.gelu(self.fc(self.ln2(x))))


def sinusoidal_encoding(length: int, d: int) -> Tensor:
    """Standard sinusoidal positional encoding (length, d)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(10000.0) / d))
    pe = torch.zeros(length, d)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


def beta_nll_loss(mean: Tensor, var: Tensor, target: Tensor, weight: Tensor | None = None,
                  beta: float = 0.5, total_weight: Tensor | None = None) -> Tensor:
    """beta-NLL (Seitzer et al. 2022; DSPoser Eq. 2-3), averaged over weighted elements.

    sg(var^beta) * (log var / 2 + (mean - target)^2 / (2 var)); beta = 0 is the plain Gaussian NLL
    (without the constant log(2 pi)/2). weight broadcasts to mean's shape (1 = counts, 0 = ignore).
    total_weight: the denominator instead of this batch's weight sum (data-parallel training
    divides a rank's share by the whole batch's count).
    """
    nll = 0.5 * torch.log(var) + 0.5 * (mean - target) ** 2 / var
    if beta > 0:
        nll = nll * var.detach() ** beta
    if weight is None:
        return nll.mean()
    weight = weight.expand_as(nll)
    denominator = weight.sum() if total_weight is None else total_weight
    return (nll * weight).sum() / denominator.clamp_min(1.0)


def decompose_uncertainty(member_mean: Tensor, member_var: Tensor
                          ) -> tuple[Tensor, Tensor, Tensor]:
    """Ensemble mean, aleatoric (mean of variances), epistemic (population variance of means).

    Inputs have the member dimension first. DSPoser Eq. 4-6; total = aleatoric + epistemic.
    """
    mean = member_mean.mean(0)
    aleatoric = member_var.mean(0)
    epistemic = ((member_mean - mean) ** 2).mean(0)
    return mean, aleatoric, epistemic


class HandImputer(nn.Module):
    """M-member uncertainty-aware MAE. Inputs normalised and canonicalised (see hand_window.py)."""

    def __init__(self, cfg: ImputerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        m, d, dd = cfg.n_members, cfg.d_model, cfg.d_dec
        self.embed_head = GroupedLinear(m, cfg.head_dim, d)
        self.embed_left = GroupedLinear(m, cfg.hand_dim, d)
        self.embed_right = GroupedLinear(m, cfg.hand_dim, d)
        self.part_enc = nn.Parameter(torch.zeros(m, NUM_PARTS, d))
        self.enc_blocks = nn.ModuleList(Block(m, d, cfg.n_heads, cfg.mlp_ratio)
                                        for _ in range(cfg.n_enc_layers))
        self.enc_norm = GroupedLayerNorm(m, d)
        self.dec_embed = GroupedLinear(m, d, dd)
        self.mask_token = nn.Parameter(torch.zeros(m, dd))
        self.part_dec = nn.Parameter(torch.zeros(m, NUM_PARTS, dd))
        self.dec_blocks = nn.ModuleList(Block(m, dd, cfg.n_heads, cfg.mlp_ratio)
                                        for _ in range(cfg.n_dec_layers))
        self.dec_norm = GroupedLayerNorm(m, dd)
        self.head_mean = GroupedLinear(m, dd, cfg.hand_dim)
        self.head_var = GroupedLinear(m, dd, cfg.hand_dim)
        self.register_buffer("pe_enc", sinusoidal_encoding(cfg.window, d), persistent=False)
        self.register_buffer("pe_dec", sinusoidal_encoding(cfg.window, dd), persistent=False)
        self._init_members(cfg.seed)

    def _init_members(self, seed: int) -> None:
        """Each member gets its own generator, so members differ only by initialisation.

        Input embeddings use Xavier-uniform (as MAE): with the 0.02 normal init of the other
        layers the 9- or 18-d inputs would start ~15x smaller than the unit-amplitude sinusoidal
        encoding and the model would first learn to ignore its inputs.
        """
        embeds = {"embed_head.weight", "embed_left.weight", "embed_right.weight"}
        for i in range(self.cfg.n_members):
            g = torch.Generator().manual_seed(seed * 1000 + i)
            for name, p in self.named_parameters():
                with torch.no_grad():
                    if name in embeds:
                        fan_in, fan_out = p.shape[1], p.shape[2]
                        bound = math.sqrt(6.0 / (fan_in + fan_out))
                        p[i].copy_((torch.rand(p[i].shape, generator=g) * 2 - 1) * bound)
                    elif name.endswith("weight") and p.dim() == 3:  # other GroupedLinear
                        p[i].copy_(torch.randn(p[i].shape, generator=g) * 0.02)
                    elif name in ("part_enc", "part_dec", "mask_token"):
                        p[i].copy_(torch.randn(p[i].shape, generator=g) * 0.02)

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def _tokens(self, head: Tensor, hands: Tensor) -> Tensor:
        """(M, B, T, 18), (M, B, T, 2, D) -> tokens (M, B, 3T, d), ordered [head | left | right]."""
        t = head.shape[2]
        pe = self.pe_enc[:t]  # (T, d)
        x_head = self.embed_head(head) + self.part_enc[:, None, 0:1]
        x_left = self.embed_left(hands[:, :, :, 0]) + self.part_enc[:, None, 1:2]
        x_right = self.embed_right(hands[:, :, :, 1]) + self.part_enc[:, None, 2:3]
        return torch.cat([x_head + pe, x_left + pe, x_right + pe], dim=2)

    def forward(self, head: Tensor, hands: Tensor, visible: Tensor, prior: Tensor | None = None,
                gap: Tensor | None = None, use_attention_mask: bool = True
                ) -> tuple[Tensor, Tensor]:
        """Member means and variances for both hands.

        head (B, T, 18) or (M, B, T, 18); hands (B, T, 2, D) or (M, B, T, 2, D); visible (B, T, 2)
        or (M, B, T, 2) bool. A leading M lets each member see its own batch in training.
        Returns mean, var: (M, B, T, 2, D) in normalised canonical units.
        use_attention_mask=False exists only so tests can show the mask is what blocks leakage.
        prior and gap are ignored (they are the residual imputer's inputs).
        """
        m = self.cfg.n_members
        if head.dim() == 3:
            head = head.unsqueeze(0).expand(m, *head.shape)
            hands = hands.unsqueeze(0).expand(m, *hands.shape)
            visible = visible.unsqueeze(0).expand(m, *visible.shape)
        mm, b, t = head.shape[:3]
        x = self._tokens(head, hands)  # (M, B, 3T, d)
        vis_tokens = torch.cat([torch.ones_like(visible[..., 0]), visible[..., 0],
                                visible[..., 1]], dim=2)  # (M, B, 3T) head always visible
        key_bias = None
        if use_attention_mask:
            key_bias = torch.where(vis_tokens, 0.0, -1e9).to(x.dtype)[:, :, None, None, :]
        for blk in self.enc_blocks:
            x = blk(x, key_bias)
        x = self.dec_embed(self.enc_norm(x))  # (M, B, 3T, dd)
        # MAE: invisible hand tokens carry nothing from the encoder, only the mask token.
        mask_tok = self.mask_token[:, None, None, :].expand_as(x)
        x = torch.where(vis_tokens[..., None], x, mask_tok)
        pe = self.pe_dec[:t]
        part = self.part_dec[:, None].repeat_interleave(t, dim=2)  # (M, 1, 3T, dd)
        x = x + part + torch.cat([pe, pe, pe], dim=0)
        for blk in self.dec_blocks:
            x = blk(x, None)
        x = self.dec_norm(x)[:, :, t:]  # hand tokens (M, B, 2T, dd): [left | right]
        mean = self.head_mean(x)
        var = F.softplus(self.head_var(x)) + self.cfg.var_floor
        d = self.cfg.hand_dim
        mean = mean.reshape(mm, b, 2, t, d).transpose(2, 3)  # (M, B, T, 2, D)
        var = var.reshape(mm, b, 2, t, d).transpose(2, 3)
        return mean, var
