"""The training-free prior: interpolation, hold, gaps, head-relative mean (known answers)."""

from __future__ import annotations

import numpy as np

from dsposer_ros.inference import hand_prior as hp
from dsposer_ros.training.synthetic import make_windows


def line(t: int) -> np.ndarray:
    x = np.zeros((t, 2, 3))
    x[:, :, 0] = np.arange(t)[:, None]
    return x


def test_interpolation_is_exact_on_a_line_and_holds_at_the_ends() -> None:
    t = 10
    hands = line(t)
    vis = np.zeros((t, 2), bool)
    vis[[2, 6], 0] = True
    fallback = np.full_like(hands, -7.0)
    out = hp.interpolate_observations(hands, vis, fallback)
    np.testing.assert_allclose(out[2:7, 0, 0], np.arange(2, 7))
    assert (out[:2, 0, 0] == 2).all() and (out[7:, 0, 0] == 6).all()
    assert (out[:, 1] == -7).all()  # the right hand was never seen
    held = hp.hold_observations(hands, vis, fallback)
    assert held[:, 0, 0].tolist() == [2, 2, 2, 2, 2, 2, 6, 6, 6, 6]


def test_gap_features() -> None:
    vis = np.zeros((8, 2), bool)
    vis[3, 0] = True
    g = hp.gap_features(vis)
    assert g.shape == (8, 2, 3)
    np.testing.assert_allclose(g[:, 0, 0], vis[:, 0])
    np.testing.assert_allclose(g[:, 0, 1] * 8, [8, 8, 8, 0, 1, 2, 3, 4])
    np.testing.assert_allclose(g[:, 0, 2] * 8, [3, 2, 1, 0, 8, 8, 8, 8])
    assert (g[:, 1, 1:] == 1).all()


def test_head_relative_prior_round_trip() -> None:
    w = make_windows(6, 16, 9, seed=4)
    head = w.head.astype(np.float64)
    off = np.array([[0.3, 0.2, -0.5, 1, 0, 0, 0, 1, 0], [0.3, -0.2, -0.5, 0, 1, 0, -1, 0, 0.0]])
    hands = hp.head_relative_prior(head, off)
    np.testing.assert_allclose(hp.fit_head_relative_mean(head, hands), off, atol=1e-9)


def test_prior_uses_observations_where_there_are_some() -> None:
    w = make_windows(4, 16, 3, seed=5)
    vis = np.zeros((4, 16, 2), bool)
    vis[:, 5, 0] = True
    off = np.zeros((2, 3))
    prior = hp.hand_prior(w.head, w.hands, vis, off)
    np.testing.assert_allclose(prior[:, :, 0], np.repeat(w.hands[:, 5:6, 0], 16, 1), atol=1e-6)
    np.testing.assert_allclose(prior[:, :, 1], w.head[:, :, 12:15], atol=1e-6)
