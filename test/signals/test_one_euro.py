"""One Euro filter: smooths flicker at rest, follows fast motion closely, restarts on jumps."""

from __future__ import annotations

import numpy as np

from dsposer_ros.signals.one_euro import OneEuroFilter

P = 33_333_333


def test_still_noisy_points_are_smoothed_and_a_constant_passes_unchanged() -> None:
    rng = np.random.default_rng(0)
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.0)
    truth = np.array([[0.1, 0.2, 0.3], [1.0, 0.0, -0.5]])
    noisy = truth + rng.normal(0, 0.01, (300, 2, 3))
    out = np.stack([f(x, i * P) for i, x in enumerate(noisy)])
    assert out.shape == noisy.shape
    raw_err = np.abs(noisy[100:] - truth).mean()
    assert np.abs(out[100:] - truth).mean() < 0.4 * raw_err
    g = OneEuroFilter()
    assert all(np.allclose(g(truth, i * P), truth) for i in range(10))


def test_speed_raises_the_cutoff_so_fast_motion_lags_less() -> None:
    t = np.arange(120) / 30.0
    ramp = np.stack([2.0 * t, 0 * t, 0 * t], -1)[:, None]  # 2 m/s
    lag = {}
    for beta in (0.0, 4.0):
        f = OneEuroFilter(min_cutoff_hz=1.0, beta=beta)
        out = np.stack([f(x, i * P) for i, x in enumerate(ramp)])
        lag[beta] = float(np.abs(out[-1] - ramp[-1]).max())
    assert lag[4.0] < 0.3 * lag[0.0]


def test_a_step_back_or_a_gap_restarts_from_the_new_sample() -> None:
    f = OneEuroFilter(min_cutoff_hz=0.5, beta=0.0)
    a, b = np.zeros((1, 3)), np.ones((1, 3))
    f(a, 10 * P)
    assert np.abs(f(b, 11 * P) - b).max() > 0.5  # smoothed: far from b
    assert np.allclose(f(b, 5 * P), b)  # back in time
    f(a, 6 * P)
    assert np.allclose(f(b, 6 * P + 2 * 10**9), b)  # 2 s gap
    assert np.allclose(f(b * np.nan, 100 * P), b * np.nan, equal_nan=True)
    assert np.allclose(f(b, 101 * P), b)  # a NaN state does not stay
