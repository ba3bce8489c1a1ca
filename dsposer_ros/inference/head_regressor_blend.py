"""Blend of the imputer's mean with a head-only regressor for hands not seen in the window.

Where a hand is not seen anywhere in the 40-frame window (most windows at the 90-degree cone:
2-8 % of frames visible on the Bandai test split) the imputer answers from the head alone, and a
plain MLP that sees only the head window (models/hand_head_regressor) does that better on the
content both were trained on (test dataset-2, cone: 9.3 vs 10.4 cm). Their errors are only partly
correlated, so a weighted mean beats both there. On other content (dataset-1's daily acts,
fighting, dance) the regressor is the worse of the two, and the two disagree more than they do on
validation data; so the weight is read from the disagreement ratio

    rho = sum over the window's frames |regressor - imputer|^2 / (T * expected),

`expected` being the mean squared disagreement on validation windows: a large rho means one of
them is off its data, and on validation that one is mostly the regressor, so the weight falls.

One weight per rho bin, each the minimum-MSE weight of two correlated estimates,
w = (E[e_m^2] - E[e_m e_h]) / E[(e_m - e_h)^2] clipped to [0, 1], fitted on the validation split
with the two Bandai datasets weighted equally (evaluation.head_blend_fit). Hands seen somewhere
in the window are left alone: next to observations the imputer is far better, and a first
version that blended them too (by distance to the nearest observation) cost dataset-1 up to
1.8 cm on validation windows when fitted on dataset-2 (models/hand_imputer/model_card.md).
Positions only (the regressor predicts wrist positions); the variances are the imputer's (the
mixture variance was worse in NLL on validation). numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POS = slice(0, 3)
RHO_EDGES = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def unseen_hands(visible: np.ndarray) -> np.ndarray:
    """(..., 1, 2) bool: the hand has no observation in the window (visible (..., T, 2))."""
    return ~visible.any(-2, keepdims=True)


def disagreement_ratio(mean: np.ndarray, regressed: np.ndarray, expected_m2: float
                       ) -> np.ndarray:
    """rho (..., 1, 2): per window and hand, the mean over frames of |regressor - imputer|^2
    (summed over x y z) over its expected value. mean (..., T, 2, D), regressed (..., T, 2, 3)."""
    d2 = ((regressed - mean[..., POS]) ** 2).sum(-1)
    return d2.mean(-2, keepdims=True) / expected_m2


@dataclass(frozen=True)
class HeadRegressorBlend:
    """Weights on the regressor per rho bin (len(rho_edges) + 1) and the expected squared
    disagreement (m^2, summed over x y z, per frame) of validation windows."""

    weights: np.ndarray
    expected_disagreement_m2: float
    rho_edges: tuple[float, ...] = RHO_EDGES

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, np.float64)
        edges = tuple(float(e) for e in self.rho_edges)
        if w.shape != (len(edges) + 1,) or not np.isfinite(w).all() or (w < 0).any() or (
                w > 1).any():
            raise ValueError(f"weights must be in [0, 1], shape {(len(edges) + 1,)}; got "
                             f"{w.shape}")
        e = float(self.expected_disagreement_m2)
        if not (np.isfinite(e) and e > 0):
            raise ValueError(f"expected_disagreement_m2 must be > 0, got {e}")
        if list(edges) != sorted(edges):
            raise ValueError(f"rho_edges must increase, got {edges}")
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "expected_disagreement_m2", e)
        object.__setattr__(self, "rho_edges", edges)

    @classmethod
    def from_dict(cls, d: dict) -> HeadRegressorBlend:
        return cls(np.asarray(d["weights"], np.float64), float(d["expected_disagreement_m2"]),
                   tuple(d["rho_edges"]))

    def to_dict(self) -> dict:
        return {"weights": self.weights.round(4).tolist(),
                "expected_disagreement_m2": round(self.expected_disagreement_m2, 8),
                "rho_edges": list(self.rho_edges)}

    def rho_bin(self, mean: np.ndarray, regressed: np.ndarray) -> np.ndarray:
        rho = disagreement_ratio(mean, regressed, self.expected_disagreement_m2)
        return np.digitize(rho, self.rho_edges)

    def regressor_weight(self, mean: np.ndarray, regressed: np.ndarray, visible: np.ndarray
                         ) -> np.ndarray:
        """w (..., T, 2): the regressor's share of the published position; 0 for hands seen in
        the window. mean (..., T, 2, D) the imputer's (positions first), regressed
        (..., T, 2, 3), visible (..., T, 2)."""
        w = np.where(unseen_hands(visible), self.weights[self.rho_bin(mean, regressed)], 0.0)
        return np.broadcast_to(w, visible.shape)

    def apply(self, mean: np.ndarray, regressed: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """The blended mean (..., T, 2, D): positions moved towards the regressor by w."""
        w = self.regressor_weight(mean, regressed, visible)[..., None]
        out = np.array(mean, np.float64, copy=True)
        out[..., POS] = mean[..., POS] + w * (regressed - mean[..., POS])
        return out


def optimal_weights(sq_model: np.ndarray, sq_regressor: np.ndarray, cross: np.ndarray
                    ) -> np.ndarray:
    """Minimum-MSE weight on the second of two estimates from the summed e_m^2, e_h^2 and
    e_m e_h of each cell, clipped to [0, 1] (0 where the two never differ)."""
    den = sq_model + sq_regressor - 2.0 * cross
    w = np.where(den > 0, (sq_model - cross) / np.where(den > 0, den, 1.0), 0.0)
    return np.clip(w, 0.0, 1.0)
