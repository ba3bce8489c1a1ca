"""Precision-weighted blend of the imputer's mean with interpolation between observations.

The residual imputer starts from interpolation next to what it saw, but on motions unlike its
training data its residual can do worse than interpolation alone (unseen content at 70 % visible:
9.9 vs 6.0 cm). Interpolation's own error is predictable from the gap's geometry (frames to the
nearest observation, length of the gap) and is measured once on validation windows; the model's
error is what its variance says, and that variance grows where its members disagree, which is
where the motion is unlike what they were trained on. So on every invisible frame of a hand that
was seen somewhere in the window the two estimates are combined by their variances:

    w = k v_interp / (k v_interp + v_model),   mean = w model + (1 - w) interpolation

with one strength k chosen on validation (evaluation.blend_fit). v_model is the raw (unscaled)
total variance averaged over the position coordinates, so refitting the variance scale does not
move the mean. One weight per frame and hand applies to every dimension of the hand vector (the
interpolated 6D rotation too). Observed frames and hands never seen in the window are unchanged.
numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.inference.hand_prior import observation_neighbours

MAX_NEAREST = 40  # frames; farther gaps share the last row
MAX_SPAN = 41  # frames between the two observations; 0 = observed on one side only
POS = slice(0, 3)


def gap_geometry(visible: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame and hand of visible (..., T, 2): frames to the nearest observation (0 on observed
    frames), the gap's length between its two observations (0 where there is one on one side
    only), both clipped to the table, and whether the hand was seen anywhere in the window."""
    prev, nxt = observation_neighbours(visible)
    idx = np.arange(visible.shape[-2])[:, None]
    big = 10 * (MAX_SPAN + 1)
    d_prev = np.where(prev >= 0, idx - prev, big)
    d_next = np.where(nxt >= 0, nxt - idx, big)
    nearest = np.clip(np.minimum(d_prev, d_next), 0, MAX_NEAREST)
    both = (prev >= 0) & (nxt >= 0)
    span = np.where(both, np.clip(d_prev + d_next, 0, MAX_SPAN), 0)
    return nearest, span, (prev >= 0) | (nxt >= 0)


@dataclass(frozen=True)
class InterpolationBlend:
    """Interpolation's mean squared error per position coordinate (m^2) by (nearest, span), and
    the strength k (see the module docstring)."""

    variance_m2: np.ndarray  # (MAX_NEAREST + 1, MAX_SPAN + 1)
    strength: float

    def __post_init__(self) -> None:
        v = np.asarray(self.variance_m2, np.float64)
        if v.shape != (MAX_NEAREST + 1, MAX_SPAN + 1) or not np.isfinite(v).all() or (v < 0).any():
            raise ValueError(f"variance_m2 must be finite, >= 0, shape "
                             f"{(MAX_NEAREST + 1, MAX_SPAN + 1)}; got {v.shape}")
        if not (np.isfinite(self.strength) and self.strength > 0):
            raise ValueError(f"strength must be > 0, got {self.strength}")
        object.__setattr__(self, "variance_m2", v)

    @classmethod
    def from_dict(cls, d: dict) -> InterpolationBlend:
        return cls(np.asarray(d["variance_m2"], np.float64), float(d["strength"]))

    def to_dict(self) -> dict:
        return {"variance_m2": self.variance_m2.round(8).tolist(), "strength": self.strength}

    def model_weight(self, visible: np.ndarray, model_var: np.ndarray) -> np.ndarray:
        """w (..., T, 2) in [0, 1]; 1 on observed frames and for hands not seen in the window.
        model_var (..., T, 2, D): raw total variance, positions first."""
        nearest, span, anchored = gap_geometry(visible)
        v_interp = self.strength * self.variance_m2[nearest, span]
        v_model = np.maximum(model_var[..., POS].mean(-1), 1e-12)
        w = v_interp / (v_interp + v_model)
        return np.where(anchored & ~visible, w, 1.0)

    def apply(self, mean: np.ndarray, interpolated: np.ndarray, visible: np.ndarray,
              model_var: np.ndarray) -> np.ndarray:
        """The blended mean (..., T, 2, D) from the model's mean, the interpolation (the prior,
        same layout) and the model's raw total variance."""
        w = self.model_weight(visible, model_var)[..., None]
        return w * mean + (1.0 - w) * interpolated


def fit_interpolation_variance(nearest: np.ndarray, span: np.ndarray, sq_error: np.ndarray,
                               min_count: int = 20) -> np.ndarray:
    """Table of mean squared error per coordinate from samples (invisible anchored frames).

    A cell with fewer than min_count samples takes the mean of its row (same distance to the
    nearest observation, any span); an empty row takes the row before it (the first non-empty
    row above for row 0), so the table never has holes."""
    shape = (MAX_NEAREST + 1, MAX_SPAN + 1)
    total, count = np.zeros(shape), np.zeros(shape)
    np.add.at(total, (nearest, span), sq_error)
    np.add.at(count, (nearest, span), 1)
    if not count.any():
        raise ValueError("no samples to fit the interpolation variance on")
    table = np.where(count >= min_count, total / np.maximum(count, 1), np.nan)
    rows = total.sum(1) / np.maximum(count.sum(1), 1)
    has_row = count.sum(1) > 0
    for d in range(shape[0]):
        fill = rows[d] if has_row[d] else np.nan
        table[d] = np.where(np.isnan(table[d]), fill, table[d])
    filled = [d for d in range(shape[0]) if has_row[d]]
    for d in range(shape[0]):
        if not has_row[d]:
            earlier = [r for r in filled if r < d]
            table[d] = table[earlier[-1] if earlier else filled[0]]
    return table
