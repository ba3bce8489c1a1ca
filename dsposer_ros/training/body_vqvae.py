"""VQ-VAE over body windows (DSPoser App. D.1, after T2M-GPT): 1-D convolutions over time, one
code per frame (encoder and decoder stride 1, as the paper), EMA codebook with dead-code reset.

Body vectors are dsposer_ros/data/body_repr.py's (B, T, 132): 22 joint rotations in 6D (root in
the headset's canonical frame, the others local); the body is placed by its head on the headset.
The model normalises them with training mean/std held as buffers, so it takes and returns raw body
vectors and its ONNX graphs need no side file for that.

    encoder: (B, T, 132) -> (B, code_dim, T) -> nearest code -> indices (B, T)
    decoder: indices (B, T) -> codebook (B, code_dim, T) -> (B, T, 132)

The codebook is not a parameter: it follows exponential moving averages of the encoder outputs
assigned to each code (van den Oord et al. 2017, App. A.1), and codes nobody used for a while are
reset to random encoder outputs of the batch (T2M-GPT). Under DistributedDataParallel those
statistics are summed over ranks and the reset draws from the gathered batch with a generator
seeded alike on every rank, so every rank keeps the same codebook as one process would.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import BODY_DIM
from dsposer_ros.training.distributed import all_gather_cat, all_reduce_sum


@dataclass
class VQVAEConfig:
    window: int = 40
    body_dim: int = BODY_DIM
    width: int = 128  # channels of the convolutions
    code_dim: int = 64
    codebook_size: int = 512
    stages: int = 2  # conv + residual stack per stage
    depth: int = 2  # residual blocks per stage (dilations growth**0, growth**1, ...)
    dilation_growth: int = 3
    stride: int = 1  # temporal stride per stage: 1 = one code per frame (paper); 2 halves T
    ema_decay: float = 0.99
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def tokens(self) -> int:
        """Codes per window."""
        return self.window // self.stride**self.stages


# --- geometry in torch (the same conventions as dsposer_ros.geometry / body_repr) ----------------


def rot6d_to_matrix(d6: Tensor) -> Tensor:
    """(..., 6) column-wise first two columns -> (..., 3, 3) by Gram-Schmidt."""
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = F.normalize(a1, dim=-1, eps=1e-8)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def _levels() -> list[list[int]]:
    """Joints grouped by depth in the tree (root excluded), so FK takes one step per level."""
    depth = [0] * skeleton.NUM_JOINTS
    for j in range(1, skeleton.NUM_JOINTS):
        depth[j] = depth[skeleton.PARENTS[j]] + 1
    return [
        [j for j in range(skeleton.NUM_JOINTS) if depth[j] == d] for d in range(1, max(depth) + 1)
    ]


_LEVELS = _levels()
_ORDER = [0] + [j for level in _LEVELS for j in level]  # joint at each slot of the FK tensors
_SLOT = [_ORDER.index(j) for j in range(skeleton.NUM_JOINTS)]  # slot of each joint


def forward_kinematics(body: Tensor, offsets_m: Tensor) -> Tensor:
    """Joint positions (B, T, 22, 3), relative to the head joint, of body vectors (B, T, 132)
    with bone offsets (B, 22, 3): the placement of body_repr.decode_body up to the headset."""
    rot = rot6d_to_matrix(body.unflatten(-1, (skeleton.NUM_JOINTS, 6)))
    glob = rot[..., :1, :, :]  # (B, T, slots so far, 3, 3)
    pos = torch.zeros_like(body[..., None, :3])  # (B, T, slots so far, 3), pelvis at 0
    for level in _LEVELS:
        parent = [_SLOT[skeleton.PARENTS[j]] for j in level]
        g_parent = glob[..., parent, :, :]
        off = offsets_m[:, None, level, :, None]  # (B, 1, L, 3, 1)
        glob = torch.cat([glob, g_parent @ rot[..., level, :, :]], dim=-3)
        pos = torch.cat([pos, pos[..., parent, :] + (g_parent @ off).squeeze(-1)], dim=-2)
    pos = pos[..., _SLOT, :]
    return pos - pos[..., skeleton.HEAD : skeleton.HEAD + 1, :]


# --- network ----------------------------------------------------------------------------------


class ResBlock(nn.Module):
    def __init__(self, width: int, dilation: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.proj = nn.Conv1d(width, width, 1)

    def forward(self, x: Tensor) -> Tensor:  # (B, C, T)
        return x + self.proj(F.relu(self.conv(F.relu(x))))


def _res_stack(cfg: VQVAEConfig, reverse: bool) -> nn.Sequential:
    dilations = [cfg.dilation_growth**i for i in range(cfg.depth)]
    return nn.Sequential(
        *[ResBlock(cfg.width, d) for d in (dilations[::-1] if reverse else dilations)]
    )


class Encoder(nn.Module):
    def __init__(self, cfg: VQVAEConfig) -> None:
        super().__init__()
        w, s = cfg.width, cfg.stride
        layers: list[nn.Module] = [nn.Conv1d(cfg.body_dim, w, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.stages):
            down = nn.Conv1d(w, w, 3, padding=1) if s == 1 else nn.Conv1d(w, w, 2 * s, s, s // 2)
            layers += [down, _res_stack(cfg, reverse=False)]
        layers.append(nn.Conv1d(w, cfg.code_dim, 3, padding=1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:  # (B, D, T) -> (B, code_dim, T')
        return self.net(x)


class Decoder(nn.Module):
    def __init__(self, cfg: VQVAEConfig) -> None:
        super().__init__()
        w = cfg.width
        layers: list[nn.Module] = [nn.Conv1d(cfg.code_dim, w, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.stages):
            layers.append(_res_stack(cfg, reverse=True))
            if cfg.stride > 1:
                layers.append(nn.Upsample(scale_factor=cfg.stride, mode="nearest"))
            layers.append(nn.Conv1d(w, w, 3, padding=1))
        layers += [
            nn.Conv1d(w, w, 3, padding=1),
            nn.ReLU(),
            nn.Conv1d(w, cfg.body_dim, 3, padding=1),
        ]
        self.net = nn.Sequential(*layers)

    def forward(self, z: Tensor) -> Tensor:  # (B, code_dim, T') -> (B, D, T)
        return self.net(z)


def decoder_reach(cfg: VQVAEConfig) -> int | None:
    """How many earlier codes a decoded frame depends on (stride 1; None otherwise).

    Every layer is a zero-padded convolution over time, so decoding a window's last n + reach
    codes gives its newest n frames exactly: a live stream publishes one or two frames of forty
    and needs only those. Kernel 3 with dilation d reaches d frames back; the Decoder above has
    one such layer in front, a residual stack and a convolution per stage, and two at the end.
    """
    if cfg.stride != 1:
        return None
    stack = sum(cfg.dilation_growth**i for i in range(cfg.depth))
    return 1 + cfg.stages * (stack + 1) + 2


class EMAQuantiser(nn.Module):
    """Nearest-code quantiser with EMA codebook updates and dead-code reset (see module doc)."""

    def __init__(self, codebook_size: int, code_dim: int, decay: float) -> None:
        super().__init__()
        self.decay = decay
        self.register_buffer("codebook", torch.zeros(codebook_size, code_dim))
        self.register_buffer("code_sum", torch.zeros(codebook_size, code_dim))
        self.register_buffer("code_count", torch.zeros(codebook_size))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    def nearest(self, flat: Tensor) -> Tensor:
        """Index of the nearest code of each row of flat (N, code_dim) -> (N,) int64."""
        cb = self.codebook
        dist = (flat**2).sum(1, keepdim=True) - 2 * flat @ cb.t() + (cb**2).sum(1)[None, :]
        return dist.argmin(dim=1)

    @torch.no_grad()
    def _random_rows(self, flat: Tensor, n: int, gen: torch.Generator | None) -> Tensor:
        pool = all_gather_cat(flat)
        return pool[torch.randint(0, pool.shape[0], (n,), generator=gen)]

    @torch.no_grad()
    def _update(self, flat: Tensor, idx: Tensor, gen: torch.Generator | None) -> None:
        k = self.codebook.shape[0]
        count = all_reduce_sum(torch.bincount(idx, minlength=k).to(flat.dtype))
        total = all_reduce_sum(torch.zeros_like(self.code_sum).index_add_(0, idx, flat))
        self.code_sum.mul_(self.decay).add_(total, alpha=1 - self.decay)
        self.code_count.mul_(self.decay).add_(count, alpha=1 - self.decay)
        used = (self.code_count >= 1.0)[:, None]
        mean = self.code_sum / self.code_count.clamp(min=1e-6)[:, None]
        self.codebook.copy_(torch.where(used, mean, self._random_rows(flat, k, gen)))

    def forward(
        self, z: Tensor, gen: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """z (B, C, T) -> quantised z (B, C, T, straight-through), indices (B, T), commitment
        loss and codebook perplexity (scalars)."""
        b, c, t = z.shape
        flat = z.permute(0, 2, 1).reshape(-1, c)
        if self.training and not bool(self.initialised):
            with torch.no_grad():
                self.codebook.copy_(self._random_rows(flat, self.codebook.shape[0], gen))
                self.code_sum.copy_(self.codebook)
                self.code_count.fill_(1.0)
                self.initialised.fill_(True)
        idx = self.nearest(flat.detach())
        if self.training:
            self._update(flat.detach(), idx, gen)
        zq = self.codebook[idx]
        commit = F.mse_loss(flat, zq.detach())
        with torch.no_grad():
            p = torch.bincount(idx, minlength=self.codebook.shape[0]).float()
            p = all_reduce_sum(p)
            p = p / p.sum()
            perplexity = torch.exp(-(p * torch.log(p + 1e-10)).sum())
        zq = flat + (zq - flat).detach()
        return zq.view(b, t, c).permute(0, 2, 1), idx.view(b, t), commit, perplexity


class BodyVQVAE(nn.Module):
    def __init__(self, cfg: VQVAEConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("body_mean", torch.zeros(cfg.body_dim))
        self.register_buffer("body_std", torch.ones(cfg.body_dim))
        self.encoder = Encoder(cfg)
        self.quantiser = EMAQuantiser(cfg.codebook_size, cfg.code_dim, cfg.ema_decay)
        self.decoder = Decoder(cfg)

    def set_normalisation(self, mean: Tensor, std: Tensor) -> None:
        self.body_mean.copy_(mean)
        self.body_std.copy_(std)

    def num_params(self, part: nn.Module | None = None) -> int:
        return sum(p.numel() for p in (part or self).parameters())

    def _encode(self, body: Tensor) -> Tensor:  # (B, T, D) -> (B, code_dim, T')
        return self.encoder(((body - self.body_mean) / self.body_std).transpose(1, 2))

    def _decode(self, zq: Tensor) -> Tensor:  # (B, code_dim, T') -> (B, T, D)
        return self.decoder(zq).transpose(1, 2) * self.body_std + self.body_mean

    def encode(self, body: Tensor) -> Tensor:
        """Raw body vectors (B, T, 132) -> code indices (B, T')."""
        z = self._encode(body)
        b, c, t = z.shape
        return self.quantiser.nearest(z.permute(0, 2, 1).reshape(-1, c)).view(b, t)

    def decode(self, indices: Tensor) -> Tensor:
        """Code indices (B, T') -> raw body vectors (B, T, 132)."""
        return self._decode(self.quantiser.codebook[indices].permute(0, 2, 1))

    def forward(
        self, body: Tensor, gen: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """body (B, T, 132) -> reconstruction (B, T, 132), indices, commitment, perplexity."""
        zq, idx, commit, perplexity = self.quantiser(self._encode(body), gen)
        return self._decode(zq), idx, commit, perplexity


@dataclass
class LossWeights:
    """Weights of the reconstruction terms (paper, AMASS: velocity and acceleration 10 each)."""

    rotation: float = 1.0  # mean |6D error|
    position: float = 10.0  # mean joint position error (m) after FK, head on the headset
    velocity: float = 10.0  # mean error of per-frame joint velocities (m/frame)
    acceleration: float = 10.0  # mean error of per-frame joint accelerations (m/frame^2)
    commitment: float = 0.02

    def to_dict(self) -> dict:
        return asdict(self)


def reconstruction_losses(
    pred: Tensor, true: Tensor, offsets_m: Tensor, w: LossWeights
) -> dict[str, Tensor]:
    """Loss terms of body vectors pred/true (B, T, 132) with offsets (B, 22, 3); 'total' sums
    the weighted terms (commitment excluded; the caller adds it)."""
    with torch.no_grad():
        q = forward_kinematics(true, offsets_m)
    d = forward_kinematics(pred, offsets_m) - q
    terms = {
        "rotation": (pred - true).abs().mean(),
        "position": d.norm(dim=-1).mean(),
        "velocity": (d[:, 1:] - d[:, :-1]).norm(dim=-1).mean(),
        "acceleration": (d[:, 2:] - 2 * d[:, 1:-1] + d[:, :-2]).norm(dim=-1).mean(),
    }
    terms["total"] = sum(getattr(w, k) * v for k, v in terms.items())
    return terms
