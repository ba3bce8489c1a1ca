"""Check the imputer against interpolation on observations it was not shown (numpy only).

The interpolation blend (inference.interpolation_blend) weighs the model against interpolation
by their variances: the model's own, and interpolation's as measured on validation windows. Both
were learnt on motions like the training data; on other motions (unseen content: dance,
fighting) the model's variance stays small while its error grows, so the blend keeps trusting it
and the result is worse than interpolating. The window itself can tell: where a hand was seen in
two or more separate runs of frames, every second run is hidden, the model is run again, and on
the hidden frames both estimates are compared with what was seen. Per window and hand, each
method's squared error over its predicted variance, averaged per hidden run, gives a factor for
its variance:

    scale = (prior_runs + sum over runs of mean(err^2 / var) / expected) / (prior_runs + runs)

expected: that method's mean ratio on validation windows (fitted with the blend), so on data
like them the factor is 1 on average; prior_runs pseudo-runs at 1: a window with no hidden run
keeps the blend as fitted.
Runs, not frames, are counted because a run's frames err together. Hidden runs with no
observation left in the window are not counted. With check_parities 2 the odd-numbered runs are
hidden too, in a second check beside the first (one more batch row, the same network run): every
run of a hand seen twice or more is then checked, the first one included.
"""

from __future__ import annotations

import numpy as np

POS = slice(0, 3)


def run_index(visible: np.ndarray) -> np.ndarray:
    """1-based index of each visible frame's run of consecutive visible frames along axis -2 of
    visible (..., T, 2); 0 on invisible frames."""
    pad = np.zeros_like(visible[..., :1, :])
    starts = visible & ~np.concatenate([pad, visible[..., :-1, :]], -2)
    return np.where(visible, np.cumsum(starts, -2), 0)


def check_visibility(visible: np.ndarray, parity: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The visibility of the check and the hidden frames: parity 0 hides the even-numbered
    runs, parity 1 the odd-numbered ones of hands seen in two or more runs (a hand seen once
    has nothing left to anchor its hidden run)."""
    if parity not in (0, 1):
        raise ValueError(f"parity must be 0 or 1, got {parity}")
    runs = run_index(visible)
    hidden = visible & (runs % 2 == parity) & (runs.max(-2, keepdims=True) >= 2)
    return visible & ~hidden, hidden


def run_ratios(hands: np.ndarray, hidden: np.ndarray, runs: np.ndarray, anchored: np.ndarray,
               model_mean: np.ndarray, model_var: np.ndarray,
               interp_mean: np.ndarray, interp_var: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each hidden run's mean squared error over variance, for the model and interpolation,
    and where there is such a run: three arrays (K, ..., 2), one row per run index.

    hands (..., T, 2, D) the observations; hidden (..., T, 2) the frames the check hid and runs
    their run index (run_index of the full visibility); anchored (..., T, 2) frames of hands
    still seen somewhere in the check's window; model_mean / interp_mean (..., T, 2, D) the
    check's estimates; model_var / interp_var (..., T, 2) their variances per position
    coordinate (m^2). Hidden runs with nothing left to anchor them are not counted."""
    use = hidden & anchored
    truth = hands[..., POS]
    ratio_m = ((model_mean[..., POS] - truth) ** 2).mean(-1) / np.maximum(model_var, 1e-12)
    ratio_i = ((interp_mean[..., POS] - truth) ** 2).mean(-1) / np.maximum(interp_var, 1e-12)
    shape = (0, *use.shape[:-2], use.shape[-1])
    out_m, out_i, has = [np.zeros(shape)], [np.zeros(shape)], [np.zeros(shape, bool)]
    for r in np.unique(runs[use]):
        sel = use & (runs == r)
        count = np.maximum(sel.sum(-2), 1)
        out_m.append((np.where(sel, ratio_m, 0.0).sum(-2) / count)[None])
        out_i.append((np.where(sel, ratio_i, 0.0).sum(-2) / count)[None])
        has.append(sel.any(-2)[None])
    return np.concatenate(out_m), np.concatenate(out_i), np.concatenate(has)


def variance_scales(ratio_m: np.ndarray, ratio_i: np.ndarray, has: np.ndarray,
                    prior_runs: float, expected: tuple[float, float] = (1.0, 1.0)
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Factors (..., 2) for the model's and interpolation's variances from run_ratios' arrays;
    expected: each method's mean ratio on validation windows, so that on data like them the
    factors are 1 on average."""
    if prior_runs <= 0:
        raise ValueError(f"prior_runs must be > 0, got {prior_runs}")
    if not all(np.isfinite(e) and e > 0 for e in expected):
        raise ValueError(f"expected ratios must be > 0, got {expected}")
    n = prior_runs + has.sum(0)
    sum_m = np.where(has, ratio_m / expected[0], 0.0).sum(0)
    sum_i = np.where(has, ratio_i / expected[1], 0.0).sum(0)
    return (prior_runs + sum_m) / n, (prior_runs + sum_i) / n
