"""Imputation metrics and baselines as plain numpy functions; units are in the names.

Arrays follow the imputer layout: positions (..., T, 3) in metres, visibility (..., T) bool.
"""

from __future__ import annotations

import numpy as np

CM_PER_M = 100.0


def position_error_cm(pred_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    """Euclidean error per frame (cm) of positions (..., 3) in metres."""
    return CM_PER_M * np.linalg.norm(pred_m - true_m, axis=-1)


def mean_error_cm(pred_m: np.ndarray, true_m: np.ndarray, where: np.ndarray) -> float:
    """Mean Euclidean position error (cm) over the frames where `where` (..., ) is true."""
    err = position_error_cm(pred_m, true_m)[where]
    return float(err.mean()) if err.size else float("nan")


def sigma_coverage(pred_m: np.ndarray, true_m: np.ndarray, var_m2: np.ndarray, k: float,
                   where: np.ndarray) -> float:
    """Share of scalar coordinates with |pred - true| <= k * sigma, over frames in `where`.

    pred_m, true_m, var_m2: (..., C) per-coordinate means, truths and variances (m^2);
    where: (...,) bool. A Gaussian gives 0.683 for k = 1 and 0.954 for k = 2.
    """
    inside = np.abs(pred_m - true_m) <= k * np.sqrt(var_m2)
    sel = inside[where]
    return float(sel.mean()) if sel.size else float("nan")


def gaussian_nll(pred_m: np.ndarray, true_m: np.ndarray, var_m2: np.ndarray, where: np.ndarray
                 ) -> float:
    """Mean per-coordinate Gaussian negative log-likelihood (nats, metres as the unit)."""
    nll = 0.5 * (np.log(2 * np.pi * var_m2) + (pred_m - true_m) ** 2 / var_m2)
    sel = nll[where]
    return float(sel.mean()) if sel.size else float("nan")


def variance_scale_for_coverage(pred_m: np.ndarray, true_m: np.ndarray, var_m2: np.ndarray,
                                where: np.ndarray, k: float = 2.0, target: float = 0.954
                                ) -> float:
    """One factor s such that k * sqrt(s * var) covers `target` of the coordinates in `where`."""
    z = (np.abs(pred_m - true_m) / np.sqrt(var_m2))[where].ravel()
    if z.size == 0:
        return 1.0
    return float((np.quantile(z, target) / k) ** 2)


def _visible_neighbours(visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the last visible frame at or before t and the first at or after t (-1: none).

    visible: (T,) bool.
    """
    t = visible.shape[0]
    idx = np.arange(t)
    prev = np.where(visible, idx, -1)
    prev = np.maximum.accumulate(prev)
    nxt = np.where(visible, idx, t)
    nxt = np.minimum.accumulate(nxt[::-1])[::-1]
    nxt = np.where(nxt == t, -1, nxt)
    return prev, nxt


def hold_last_value(values: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Fill invisible frames with the last visible value (the first one before any).

    values: (T, C); visible: (T,) bool with at least one true. Returns (T, C).
    """
    if not visible.any():
        raise ValueError("hold_last_value needs at least one visible frame")
    prev, nxt = _visible_neighbours(visible)
    src = np.where(prev >= 0, prev, nxt)
    return values[src]


def linear_interpolation(values: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Interpolate linearly between the nearest visible frames; hold at the ends.

    values: (T, C); visible: (T,) bool with at least one true. Returns (T, C).
    """
    if not visible.any():
        raise ValueError("linear_interpolation needs at least one visible frame")
    prev, nxt = _visible_neighbours(visible)
    before = np.where(prev >= 0, prev, nxt)
    after = np.where(nxt >= 0, nxt, prev)
    t = np.arange(values.shape[0])
    span = (after - before).astype(np.float64)
    w = np.where(span > 0, (t - before) / np.where(span > 0, span, 1.0), 0.0)[:, None]
    return (1 - w) * values[before] + w * values[after]
