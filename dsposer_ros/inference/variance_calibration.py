"""Variance calibration by the size of the predicted variance, with datasets weighted equally.

One variance scale fitted on the validation split (pooled, ±2σ -> 95.4 %) is set by the data
that split is mostly made of (Bandai dataset-2: 90 % of its windows), and a model is sharper
there than where it is wrong: on dataset-1 and on motions it never saw, ±2σ covered 74-85 %.
The miscalibration is not the same at every level of the predicted variance (the ensemble's
large variances are about right, its small ones too small off its training data), so the scale
is a function of the raw total variance:

    published variance = raw variance x s(v),   v = raw total variance of the hand's position
                                                    coordinates at that frame, averaged

s is fitted per bin of v (quantile edges) as the scale that makes ±2σ cover 95.4 % of that
bin's invisible position coordinates, each source dataset given the same total weight. The
published variance v s(v) is then made non-decreasing over the bins (a larger raw variance
never publishes a smaller one) and interpolated linearly in log-log between the bins' weighted
medians (s constant beyond the first and last), so it has no steps. One factor per frame and hand
scales aleatoric and epistemic variance of every dimension (the 6D rotation's too), as the single
scale did. numpy only; fitted by evaluation.imputation (`--calibration binned`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POS = slice(0, 3)
TARGET_COVERAGE = 0.954  # ±2σ of a Gaussian
FLOOR_M2 = 1e-12


def weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    """The q-quantile of x under weights w (the smallest x whose cumulative weight reaches q)."""
    order = np.argsort(x, kind="stable")
    cw = np.cumsum(w[order])
    i = min(int(np.searchsorted(cw, q * cw[-1])), len(x) - 1)
    return float(x[order][i])


def position_variance_key(total: np.ndarray) -> np.ndarray:
    """The lookup key (..., T, 2, 1): raw total variance averaged over the position coordinates."""
    return np.maximum(total[..., POS].mean(axis=-1, keepdims=True), FLOOR_M2)


def balanced_weights(groups: np.ndarray) -> np.ndarray:
    """Per-sample weights giving every group (e.g. source dataset) the same total weight."""
    names, inverse, counts = np.unique(groups, return_inverse=True, return_counts=True)
    return (counts.sum() / (len(names) * counts))[inverse]


@dataclass(frozen=True)
class VarianceCalibration:
    """s(v): scales at the bins' centres (raw total position variance, m^2)."""

    centres_m2: tuple[float, ...]
    scales: tuple[float, ...]

    def __post_init__(self) -> None:
        c, s = np.asarray(self.centres_m2), np.asarray(self.scales)
        if c.ndim != 1 or c.size == 0 or c.shape != s.shape:
            raise ValueError(f"centres ({c.size}) and scales ({s.size}) must be non-empty and "
                             "of one length")
        if not (np.isfinite(c).all() and np.isfinite(s).all() and (c > 0).all()
                and (s > 0).all() and (np.diff(c) > 0).all()):
            raise ValueError("centres must be positive and increasing, scales positive")

    def scale_at(self, key: np.ndarray) -> np.ndarray:
        """s at keys (raw total position variance, m^2), any shape."""
        key = np.maximum(np.asarray(key, np.float64), FLOOR_M2)
        c = np.log(self.centres_m2)
        published = np.log(np.asarray(self.centres_m2) * np.asarray(self.scales))
        inside = np.exp(np.interp(np.log(key), c, published)) / key
        return np.where(key < self.centres_m2[0], self.scales[0],
                        np.where(key > self.centres_m2[-1], self.scales[-1], inside))

    def factor(self, total: np.ndarray) -> np.ndarray:
        """Scale factors (..., T, 2, 1) for raw total variances (..., T, 2, D)."""
        return self.scale_at(position_variance_key(total))

    @classmethod
    def fit(cls, z: np.ndarray, key: np.ndarray, groups: np.ndarray, bins: int = 10,
            target: float = TARGET_COVERAGE, k: float = 2.0) -> VarianceCalibration:
        """From standardised errors z = |error| / sqrt(raw variance) of invisible position
        coordinates, their key (position_variance_key, one per coordinate) and source group."""
        z, key, groups = (np.asarray(a).ravel() for a in (z, key, groups))
        if not (z.size == key.size == groups.size) or z.size < bins:
            raise ValueError(f"need as many z, keys and groups, at least {bins}; got "
                             f"{z.size}, {key.size}, {groups.size}")
        w = balanced_weights(groups)
        edges = [weighted_quantile(key, w, q) for q in np.linspace(0, 1, bins + 1)[1:-1]]
        which = np.digitize(key, edges)
        centres, scales = [], []
        for b in range(bins):
            sel = which == b
            if not sel.any():
                continue
            centres.append(weighted_quantile(key[sel], w[sel], 0.5))
            scales.append((weighted_quantile(z[sel], w[sel], target) / k) ** 2)
        c, s = np.asarray(centres), np.asarray(scales)
        keep = np.concatenate([[True], np.diff(c) > 0])  # ties from a point mass of keys
        c, s = c[keep], s[keep]
        s = np.maximum.accumulate(c * s) / c  # published variance non-decreasing in raw
        return cls(tuple(float(x) for x in c), tuple(float(x) for x in s))

    def to_dict(self) -> dict:
        return {"kind": "binned_by_predicted_variance", "centres_m2": list(self.centres_m2),
                "scales": list(self.scales)}

    @classmethod
    def from_dict(cls, d: dict) -> VarianceCalibration:
        if d.get("kind") != "binned_by_predicted_variance":
            raise ValueError(f"unknown variance calibration kind {d.get('kind')!r}")
        return cls(tuple(float(x) for x in d["centres_m2"]), tuple(float(x) for x in d["scales"]))


def scale_factor(calibration: float | VarianceCalibration, total: np.ndarray
                 ) -> float | np.ndarray:
    """A single scale as is, a calibration's factors for these raw total variances."""
    if isinstance(calibration, VarianceCalibration):
        return calibration.factor(total)
    return float(calibration)
