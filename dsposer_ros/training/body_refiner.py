"""The body refiner: a small transformer that corrects the diffusion generator's body with the
conditions it was generated from.

    cond (B, T, 62) + generated body (B, T, 132) -> refined body (B, T, 132)

Why: the generator's bodies are decodings of VQ-VAE codes, so they are no better than the
codebook can say; off the training styles the VQ-VAE's own reconstruction is already as far from
the truth as the regressor's answer (models/body_vqvae/model_card.md). The refiner sees the
continuous head and hand signal beside the generated body and adds a residual to it. Its output
layer starts at zero, so before training it returns the generator's body unchanged; it is trained
(training/train_regressor.py --refine-data) on the generator's own bodies for the training windows
(training/refiner_data.py), with the regressor's losses.

The architecture is the regressor's (training/body_regressor.py: the same config and blocks), with
the generated body, normalised, concatenated to the conditions at the input.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from dsposer_ros.training.body_regressor import BodyRegressor, RegressorConfig


class BodyRefiner(BodyRegressor):
    def __init__(self, cfg: RegressorConfig) -> None:
        super().__init__(cfg, extra_inputs=cfg.body_dim)  # output layer zero: the identity
        self.register_buffer("residual_std", torch.ones(cfg.body_dim))

    def set_normalisation(  # type: ignore[override]
        self, cond_mean: Tensor, cond_std: Tensor, body_mean: Tensor, body_std: Tensor,
        residual_std: Tensor,
    ) -> None:  # fmt: skip
        """body_*: of the generated body given as input; residual_std: of the correction."""
        super().set_normalisation(cond_mean, cond_std, body_mean, body_std)
        self.residual_std.copy_(residual_std)

    def forward(self, cond: Tensor, body: Tensor) -> Tensor:
        """Raw conditions (B, T, 62) and generated body vectors (B, T, 132) -> refined body
        vectors (B, T, 132); T = cfg.window."""
        x = torch.cat([(cond - self.cond_mean) / self.cond_std,
                       (body - self.body_mean) / self.body_std], dim=-1)  # fmt: skip
        x = self.embed(x) + self.position
        for block in self.blocks:
            x = block(x)
        return body + self.head(self.norm(x)) * self.residual_std


def borrowed_residuals(
    generated: np.ndarray, truth: np.ndarray, rng: np.random.Generator, max_scale: float
) -> np.ndarray:  # fmt: skip
    """Training bodies made as wrong as the generator is off its training windows: each window's
    generated body (B, T, 132) plus another window's residual (truth - generated) of the batch,
    scaled by U(0, max_scale). The denoiser fits its training windows better than any other
    (1.88 cm there against 2.61 on validation), so the refiner would otherwise learn only the
    milder corrections of those; borrowed residuals have the generator's own structure."""
    if max_scale <= 0 or len(generated) < 2:
        return generated
    other = (np.arange(len(generated)) + rng.integers(1, len(generated))) % len(generated)
    scale = rng.uniform(0.0, max_scale, size=(len(generated), 1, 1)).astype(generated.dtype)
    return generated + scale * (truth[other] - generated[other])
