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


def test_head_relative_interpolation_follows_a_turning_walking_wearer() -> None:
    """A hand held still relative to a head that walks and turns during the gap: interpolating
    relative to the head is exact, interpolating world positions cuts the corner."""
    t = 12
    yaw = np.linspace(0.0, np.pi / 2, t)
    head = np.zeros((t, 18))
    head[:, 12:15] = np.stack([np.linspace(0, 1.2, t), np.zeros(t), np.full(t, 1.6)], -1)
    off = np.array([[0.4, 0.2, -0.4], [0.4, -0.2, -0.4]])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((t, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1
    head[:, 0:6] = np.concatenate([rot[:, :, 0], rot[:, :, 1]], -1)  # rot6d, column-wise
    hands = hp.head_relative_prior(head, off)
    np.testing.assert_allclose(hp.head_yaw(head), yaw, atol=1e-12)
    vis = np.zeros((t, 2), bool)
    vis[[0, t - 1], 0] = True  # the left hand seen at both ends only; the right hand never
    junk = np.where(vis[..., None], hands, np.nan)  # invisible frames are not read
    mean = np.zeros((2, 3))
    out = hp.head_relative_interpolation(head, junk, vis, mean)
    np.testing.assert_allclose(out[:, 0], hands[:, 0], atol=1e-12)
    np.testing.assert_allclose(out[:, 1], hp.head_relative_prior(head, mean)[:, 1])
    world = hp.interpolate_observations(np.where(vis[..., None], hands, 0.0), vis, hands)
    assert np.linalg.norm(world[:, 0] - hands[:, 0], axis=-1).max() > 0.1


def test_the_prior_kind_picks_the_interpolation() -> None:
    import pytest

    w = make_windows(3, 16, 9, seed=6)
    vis = np.zeros((3, 16, 2), bool)
    vis[:, [2, 12], 0] = True
    off = np.zeros((2, 9))
    np.testing.assert_array_equal(
        hp.hand_prior(w.head, w.hands, vis, off, kind="head_relative"),
        hp.head_relative_interpolation(w.head, w.hands, vis, off))
    np.testing.assert_array_equal(hp.hand_prior(w.head, w.hands, vis, off, kind="world"),
                                  hp.hand_prior(w.head, w.hands, vis, off))
    with pytest.raises(ValueError, match="prior kind"):
        hp.hand_prior(w.head, w.hands, vis, off, kind="cubic")
