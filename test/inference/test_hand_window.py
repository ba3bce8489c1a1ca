"""Canonicalisation: invariance to the wearer's place and heading, exact round trips."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.world_motion import move_world, rz

from dsposer_ros.errors import DataError
from dsposer_ros.inference.hand_window import (
    canonical_frame,
    canonicalise_hands,
    canonicalise_head,
    decanonicalise_hand_variance,
    decanonicalise_hands,
    pad_window,
)
from dsposer_ros.training.synthetic import make_windows


@pytest.mark.parametrize("hand_dim", [9, 3])
def test_canonical_features_ignore_place_and_heading(hand_dim: int) -> None:
    w = make_windows(6, 20, hand_dim, seed=1)
    head, hands = w.head.astype(np.float64), w.hands.astype(np.float64)
    h2, g2 = move_world(head, hands, 2.1, np.array([3.0, -4.0, 0.0]))
    f1, f2 = canonical_frame(head), canonical_frame(h2)
    np.testing.assert_allclose(canonicalise_head(head, f1), canonicalise_head(h2, f2), atol=1e-9)
    np.testing.assert_allclose(canonicalise_hands(hands, f1), canonicalise_hands(g2, f2),
                               atol=1e-9)
    # anchor frame: head at the origin in x, y and facing +x
    c = canonicalise_head(head, f1)
    np.testing.assert_allclose(c[:, -1, 12:14], 0.0, atol=1e-9)
    assert np.all(np.abs(c[:, -1, 1]) < 1e-9) and np.all(c[:, -1, 0] > 0)


def test_round_trip_means() -> None:
    w = make_windows(5, 10, 9, seed=2)
    f = canonical_frame(w.head.astype(np.float64), subtract_z=True)
    back = decanonicalise_hands(canonicalise_hands(w.hands, f), f)
    np.testing.assert_allclose(back, w.hands, atol=1e-6)
    # member dimension in front broadcasts against the per-window frame
    stacked = np.stack([canonicalise_hands(w.hands, f)] * 3)
    np.testing.assert_allclose(decanonicalise_hands(stacked, f)[2], w.hands, atol=1e-6)


def test_variance_rotates_as_diagonal_of_r_cov_rt() -> None:
    rng = np.random.default_rng(0)
    var = rng.uniform(0.1, 2.0, (4, 7, 2, 9))
    frame = canonical_frame(make_windows(4, 7, 9, seed=4).head.astype(np.float64))
    got = decanonicalise_hand_variance(var, frame)
    for n in range(4):
        r = rz(frame.yaw_rad[n])
        for blk in (slice(0, 3), slice(3, 6), slice(6, 9)):
            cov = np.einsum("ij,...j,kj->...ik", r, var[n, ..., blk], r)
            np.testing.assert_allclose(got[n, ..., blk], np.diagonal(cov, axis1=-2, axis2=-1),
                                       rtol=1e-12)
    # and it matches sampling: rotate samples, measure marginal variances
    v = np.array([0.04, 0.01, 0.02])
    samples = rng.normal(size=(200_000, 3)) * np.sqrt(v)
    r = rz(0.7)
    emp = (samples @ r.T).var(0)
    from dsposer_ros.inference.hand_window import CanonicalFrame

    f = CanonicalFrame(origin_m=np.zeros(3), yaw_rad=np.array(0.7))
    pred = decanonicalise_hand_variance(np.broadcast_to(v, (1, 1, 3)), f)[0, 0]
    np.testing.assert_allclose(pred, emp, rtol=0.02)


def test_pad_window_repeats_first_frame_and_hides_padding() -> None:
    w = make_windows(1, 5, 9, seed=0)
    head, hands, vis, n_pad = pad_window(w.head[0], w.hands[0], np.ones((5, 2), bool), 8)
    assert n_pad == 3 and head.shape == (8, 18) and hands.shape == (8, 2, 9)
    np.testing.assert_array_equal(head[:3], np.repeat(w.head[0, :1], 3, 0))
    assert not vis[:3].any() and vis[3:].all()
    with pytest.raises(DataError):
        pad_window(w.head[0], w.hands[0], vis[:5], 4)
