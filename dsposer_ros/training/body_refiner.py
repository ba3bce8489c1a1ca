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

Two output forms: ``residual`` (sessions 12-13: the generator's body plus a learned correction,
the identity at the start) and ``body`` (session 24: the body itself, as the regressor gives it,
started from a trained regressor with the generated body's input weights at zero, so it starts as
that regressor and learns how far to trust the generator; `from_regressor`). Off the training
styles the regressor was ahead of the residual form by 0.6-0.9 cm, and a residual on top of a
body the codebook cannot reach keeps the codebook's error.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from dsposer_ros.training.body_regressor import BodyRegressor, RegressorConfig

REFINER_OUTPUTS = ("residual", "body")


class BodyRefiner(BodyRegressor):
    def __init__(self, cfg: RegressorConfig, output: str = "residual") -> None:
        super().__init__(cfg, extra_inputs=cfg.body_dim)  # output layer zero: the identity
        if output not in REFINER_OUTPUTS:
            raise ValueError(f"refiner output {output!r}: expected one of {REFINER_OUTPUTS}")
        self.output = output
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
        if self.output == "body":
            return self.head(self.norm(x)) * self.body_std + self.body_mean
        return body + self.head(self.norm(x)) * self.residual_std


def from_regressor(regressor: BodyRegressor) -> BodyRefiner:
    """A refiner of output form ``body`` that gives exactly what `regressor` gives, whatever the
    generated body: its weights and normalisation, with the generated body's input columns at
    zero (the input body is normalised by the regressor's body statistics: the generator's bodies
    are bodies of the same windows)."""
    model = BodyRefiner(regressor.cfg, output="body")
    state = regressor.state_dict()
    w = state["embed.weight"]
    state["embed.weight"] = torch.cat([w, torch.zeros(w.shape[0], regressor.cfg.body_dim)], 1)
    state["residual_std"] = torch.ones(regressor.cfg.body_dim)
    model.load_state_dict(state)
    return model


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
