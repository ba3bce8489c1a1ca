"""Mask-and-replace discrete diffusion over VQ-VAE codes (VQ-Diffusion; DSPoser App. D), numpy.

States are the K code indices plus a [MASK] token (index K). One forward step t maps a code to
itself with probability alpha_t, to any code with beta_t each, and to [MASK] with gamma_t; [MASK]
stays [MASK]. Products of such matrices keep the form, so every transition s -> t (s < t) is
described by three numbers, from the cumulative schedule (index 0 = no noise):

    alpha_bar_t   probability a code is still itself after t steps (linear 1 -> 0)
    gamma_bar_t   probability it is [MASK] (linear 0 -> gamma_end)
    K beta_bar_t  probability it was replaced by a uniformly drawn code (linear 0 -> 1 - gamma_end)

    alpha_{t|s} = alpha_bar_t / alpha_bar_s
    gamma_{t|s} = 1 - (1 - gamma_bar_t) / (1 - gamma_bar_s)
    beta_{t|s}  = (1 - alpha_{t|s} - gamma_{t|s}) / K

The sampler needs the posterior q(z_s | z_t, z0) for any s < t (so it can skip steps) under the
network's distribution of z0 (DSPoser Eq. 9):

    p(z_s | z_t) = q(z_t | z_s) * sum_z0 q(z_s | z0) p(z0 | z_t, y) / q(z_t | z0)

which is O(K) per token because every matrix is identity + constant. The training side
(training/body_diffusion.py) draws z_t with the same formulas (forward_probs).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Denoiser = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (tokens, step) -> log p(z0) (N,T,K)


@dataclass(frozen=True)
class MaskReplaceSchedule:
    """The cumulative schedule of num_steps forward steps over codebook_size codes."""

    num_steps: int
    codebook_size: int
    gamma_end: float = 0.9

    @property
    def mask_token(self) -> int:
        return self.codebook_size

    def cumulative(self, t: np.ndarray | int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(alpha_bar, gamma_bar, beta_bar) after t steps, t in 0..num_steps."""
        frac = np.asarray(t, dtype=np.float64) / self.num_steps
        alpha = 1.0 - frac
        gamma = self.gamma_end * frac
        beta = (1.0 - self.gamma_end) * frac / self.codebook_size
        return alpha, gamma, beta

    def between(self, s: np.ndarray | int, t: np.ndarray | int) -> tuple[np.ndarray, ...]:
        """(alpha, gamma, beta) of the transition from step s to step t >= s."""
        a_s, g_s, _ = self.cumulative(s)
        a_t, g_t, _ = self.cumulative(t)
        alpha = a_t / np.maximum(a_s, 1e-12)
        gamma = 1.0 - (1.0 - g_t) / (1.0 - g_s)
        beta = (1.0 - alpha - gamma) / self.codebook_size
        return alpha, gamma, beta

    def matrix(self, s: int, t: int) -> np.ndarray:
        """The (K+1, K+1) transition matrix Q[z_t, z_s] from step s to step t (for tests)."""
        k = self.codebook_size
        alpha, gamma, beta = (float(x) for x in self.between(s, t))
        q = np.zeros((k + 1, k + 1))
        q[:k, :k] = alpha * np.eye(k) + beta
        q[k, :k] = gamma
        q[k, k] = 1.0
        return q

    def forward_probs(self, z0: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(z_t | z0) (..., K+1) for codes z0 (...) and steps t broadcastable to z0."""
        alpha, gamma, beta = self.cumulative(np.broadcast_to(t, np.shape(z0)))
        k = self.codebook_size
        probs = np.repeat(beta[..., None], k + 1, axis=-1)
        probs[..., k] = gamma
        np.put_along_axis(probs, np.asarray(z0)[..., None], (alpha + beta)[..., None], axis=-1)
        return probs

    def sample_forward(self, z0: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw z_t ~ q(z_t | z0)."""
        alpha, gamma, _ = self.cumulative(np.broadcast_to(t, np.shape(z0)))
        u = rng.uniform(size=np.shape(z0))
        random_code = rng.integers(0, self.codebook_size, size=np.shape(z0))
        out = np.where(u < alpha, z0, random_code)
        return np.where(u >= 1.0 - gamma, self.mask_token, out).astype(np.int64)

    def posterior(self, log_p0: np.ndarray, z_t: np.ndarray, s: int, t: int) -> np.ndarray:
        """p(z_s | z_t) (..., K+1) given log p(z0 | z_t) (..., K) over the K codes."""
        k = self.codebook_size
        p0 = np.exp(log_p0 - log_p0.max(axis=-1, keepdims=True))
        p0 /= p0.sum(axis=-1, keepdims=True)
        masked = (z_t == k)[..., None]
        code = np.minimum(z_t, k - 1)[..., None]
        onehot = np.zeros(p0.shape, dtype=bool)
        np.put_along_axis(onehot, code, True, axis=-1)
        is_code = onehot & ~masked
        a_t, g_t, b_t = (float(x) for x in self.cumulative(t))
        # w(z0) = p(z0) / q(z_t | z0)
        q_t_given_0 = np.where(masked, g_t, np.where(is_code, a_t + b_t, b_t))
        w = p0 / np.maximum(q_t_given_0, 1e-30)
        w_sum = w.sum(axis=-1, keepdims=True)
        a_s, g_s, b_s = (float(x) for x in self.cumulative(s))
        # sum_z0 q(z_s = j | z0) w(z0): codes j, then [MASK]
        mix_codes = a_s * w + b_s * w_sum
        mix_mask = g_s * w_sum
        # q(z_t | z_s = j): a code z_t comes from itself (alpha + beta) or any code (beta), never
        # from [MASK]; [MASK] comes from a code with gamma and from [MASK] surely
        alpha, gamma, beta = (float(x) for x in self.between(s, t))
        lik_codes = np.where(masked, gamma, np.where(is_code, alpha + beta, beta))
        lik_mask = masked.astype(np.float64)
        out = np.concatenate([lik_codes * mix_codes, lik_mask * mix_mask], axis=-1)
        return out / np.maximum(out.sum(axis=-1, keepdims=True), 1e-300)


def step_sequence(num_steps: int, inference_steps: int) -> list[int]:
    """Descending steps t_0 = T > t_1 > ... > 0 visited by a sampler of inference_steps steps."""
    n = max(1, min(int(inference_steps), num_steps))
    ts = np.round(np.linspace(num_steps, 0, n + 1)).astype(int)
    return [int(t) for t in ts]


def sample_categorical(
    probs: np.ndarray,
    rng: np.random.Generator,
    quantiles: np.ndarray | None = None,
    groups: int = 1,
) -> np.ndarray:
    """One index per row of probs (..., C) (inverse CDF on one uniform per row).

    quantiles (N,) for probs (N, ...): every row of probs[n] is drawn at quantiles[n] instead. Each
    draw still has the distribution's law when the quantile is uniform, but draws at one quantile
    agree wherever their distributions do: a frame whose code distribution barely changes keeps
    its code from frame to frame and window to window, where fresh uniforms flicker.

    groups G: draw from each of the N distributions G times (group-major, (G * N, ...) out, as if
    probs were tiled G times; quantiles then (G * N,)), with the cumulative sums taken once.
    """
    cdf = np.cumsum(probs, axis=-1)
    n = probs.shape[0]
    if quantiles is None:
        u = rng.uniform(size=(groups * n, *probs.shape[1:-1], 1))
    else:
        u = np.asarray(quantiles, np.float64).reshape(-1, *([1] * (probs.ndim - 1)))
    u = u.reshape(groups, n, *u.shape[1:]) * cdf[None, ..., -1:]
    idx = np.minimum((cdf[None] < u).sum(axis=-1), probs.shape[-1] - 1)
    return idx.reshape(groups * n, *probs.shape[1:-1]).astype(np.int64)


def generate_codes(
    denoise: Denoiser,
    schedule: MaskReplaceSchedule,
    shape: tuple[int, int],
    inference_steps: int,
    rng: np.random.Generator,
    fixed: np.ndarray | None = None,
    fixed_count: int = 0,
    quantiles: np.ndarray | None = None,
    groups: int = 1,
    last_probs: list[np.ndarray] | None = None,
) -> np.ndarray:
    """Codes (N, T) denoised from all-[MASK] in inference_steps steps (reverse of Eq. 9).

    fixed (N, fixed_count): codes of the first fixed_count frames, kept as they are (clean) at
    every step, so the new frames are generated to continue them. quantiles (N,): draw every
    token of row n at that quantile of its distribution instead of at a fresh uniform (coupled
    sampling, see sample_categorical). groups G (no fixed codes): the N rows are G groups of
    N / G whose denoiser inputs are equal (samples with the same conditions), so the first step
    runs the denoiser on N / G rows only (denoise then gets N / G rows) and draws G times.
    last_probs: a list the last step's code distributions p(z0) (N or N / G, T, K) are appended
    to (the fixed frames' one-hot), for decoding their expectation instead of a draw.
    """
    if groups > 1 and (fixed_count or shape[0] % groups):
        raise ValueError("groups need no fixed codes and a row count they divide")
    tokens = np.full((shape[0] // groups, shape[1]), schedule.mask_token, dtype=np.int64)
    if fixed_count:
        tokens[:, :fixed_count] = fixed[:, :fixed_count]
    seq = step_sequence(schedule.num_steps, inference_steps)
    for t, s in itertools.pairwise(seq):
        g = groups if tokens.shape[0] < shape[0] else 1  # the draws differ after the first
        step = np.full(tokens.shape[0], t, dtype=np.int64)
        log_p0 = denoise(tokens, step)
        if s == 0:  # the last move: z0 itself from the network's distribution
            p = np.exp(log_p0 - log_p0.max(axis=-1, keepdims=True))
            nxt = sample_categorical(p, rng, quantiles, g)
            if last_probs is not None:
                p /= p.sum(axis=-1, keepdims=True)
                if fixed_count:  # the kept frames are sure of their codes
                    kept = p[:, :fixed_count]
                    kept[:] = 0.0
                    np.put_along_axis(kept, fixed[:, :fixed_count, None], 1.0, axis=-1)
                last_probs.append(p)
        else:
            nxt = sample_categorical(schedule.posterior(log_p0, tokens, s, t), rng, quantiles, g)
        if fixed_count:
            nxt[:, :fixed_count] = fixed[:, :fixed_count]
        tokens = nxt
    return tokens
