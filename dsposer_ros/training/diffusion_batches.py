"""Training batches of the body diffusion model: conditions in the run-time mix of guidance modes
and uncertainty types, noised codes, and the clean prefixes that teach continuity (numpy + torch).

Per window of a batch: a guidance mode from GUIDANCE_MODES and an uncertainty type from
UNCERTAINTY_TYPES, uniformly, the conditions built by inference.body_condition (the function the
generator calls at run time); a share of windows gets head_only_condition instead. With
probability prefix_share a window keeps a clean prefix of random length (1..T-1 frames): those
codes are given uncorrupted and left out of the loss, as the generator fixes the codes of frames
it already published when the window moves on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from dsposer_ros.inference.body_condition import (
    GUIDANCE_MODES,
    UNCERTAINTY_TYPES,
    condition_features,
    head_only_condition,
    select_variance,
)
from dsposer_ros.inference.discrete_diffusion import MaskReplaceSchedule

TRAIN_KEYS = ("head", "mean", "aleatoric", "epistemic", "codes")


@dataclass(frozen=True)
class BatchMix:
    head_only_share: float = 0.05
    prefix_share: float = 0.5


def mixed_conditions(
    data: dict[str, np.ndarray], idx: np.ndarray, rng: np.random.Generator, head_only_share: float
) -> np.ndarray:
    """Conditions (N, T, COND_DIM) of windows idx, each in a randomly drawn guidance setting."""
    n = len(idx)
    guidance = rng.integers(0, len(GUIDANCE_MODES), n)
    uncertainty = rng.integers(0, len(UNCERTAINTY_TYPES), n)
    head_only = rng.uniform(size=n) < head_only_share
    out = np.empty((n, *data["head"].shape[1:2], 62), dtype=np.float32)
    for g, mode in enumerate(GUIDANCE_MODES):
        for u, kind in enumerate(UNCERTAINTY_TYPES):
            sel = np.flatnonzero((guidance == g) & (uncertainty == u) & ~head_only)
            if sel.size == 0:
                continue
            w = idx[sel]
            var = select_variance(data["aleatoric"][w], data["epistemic"][w], kind)
            out[sel] = condition_features(data["head"][w], data["mean"][w], var, mode, rng)
    if head_only.any():
        out[head_only] = head_only_condition(data["head"][idx[head_only]])
    return out


def fixed_conditions(
    data: dict[str, np.ndarray], guidance: str, uncertainty: str, seed: int = 0
) -> np.ndarray:
    """Conditions of every window in one guidance setting (validation)."""
    rng = np.random.default_rng(seed)
    if guidance == "head_only":
        return head_only_condition(data["head"])
    var = select_variance(data["aleatoric"], data["epistemic"], uncertainty)
    return condition_features(data["head"], data["mean"], var, guidance, rng)


def condition_stats(
    data: dict[str, np.ndarray], n: int = 4096, seed: int = 0, head_only_share: float = 0.05
) -> tuple[Tensor, Tensor]:
    """Per-value mean / std of the conditions over up to n training windows in the mix."""
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(data["codes"]), min(n, len(data["codes"])), replace=False)
    cond = mixed_conditions(data, idx, rng, head_only_share).reshape(-1, 62).astype(np.float64)
    return torch.from_numpy(cond.mean(0)).float(), torch.from_numpy(cond.std(0)).float()


def prefix_lengths(n: int, window: int, share: float, gen: torch.Generator) -> Tensor:
    """Clean-prefix length per window: 0, or with probability share uniform in 1..window-1."""
    length = torch.randint(1, window, (n,), generator=gen)
    keep = torch.rand(n, generator=gen) < share
    return torch.where(keep, length, torch.zeros_like(length))


def noised_batch(
    codes: Tensor,
    schedule: MaskReplaceSchedule,
    gen: torch.Generator,
    prefix_share: float,
) -> tuple[Tensor, Tensor, Tensor]:
    """(z_t (N, T), steps (N,), loss mask (N, T)) for clean codes (N, T)."""
    from dsposer_ros.training.body_diffusion import forward_noise

    n, window = codes.shape
    t = torch.randint(1, schedule.num_steps + 1, (n,), generator=gen)
    z_t = forward_noise(codes, t, schedule, gen)
    prefix = prefix_lengths(n, window, prefix_share, gen)
    in_prefix = torch.arange(window)[None, :] < prefix[:, None]
    z_t = torch.where(in_prefix, codes, z_t)
    return z_t, t, ~in_prefix
