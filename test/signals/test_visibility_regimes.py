"""Visibility regimes: shares, span lengths, pitched camera, the training mixture."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.signals import visibility_regimes as vr


@pytest.mark.parametrize("share", [0.0, 0.1, 0.35, 0.5, 0.7, 0.8])
def test_random_spans_hit_the_share(share: float) -> None:
    vis = vr.random_spans(4000, 40, share, np.random.default_rng(0))
    assert vis.shape == (4000, 40, 2) and vis.dtype == bool
    assert abs(vis.mean() - share) < 0.02
    if share == 0.0:
        assert not vis.any()


def test_random_spans_per_window_shares() -> None:
    share = np.tile([[0.1], [0.7]], (500, 2))  # (1000, 2)
    vis = vr.random_spans(1000, 40, share, np.random.default_rng(1))
    assert abs(vis[0::2].mean() - 0.1) < 0.03 and abs(vis[1::2].mean() - 0.7) < 0.03


def test_device_spans_are_long() -> None:
    vis = vr.device_spans(2000, 40, np.random.default_rng(2))
    rises = (vis[:, 1:] & ~vis[:, :-1]).sum() + vis[:, 0].sum()
    assert vis.sum() / rises > 15  # mean tracked run, frames
    assert 0.55 < vis.mean() < 0.8


def test_pitched_camera_sees_hands_below_the_gaze() -> None:
    head = np.zeros((1, 1, 3))
    rot = np.eye(3)[None, None]
    wrists = np.array([[[[0.4, 0.0, -0.45], [0.5, 0.0, 0.3]]]])  # low in front, high in front
    assert vr.camera_mask(head, rot, wrists).tolist() == [[[True, False]]]
    assert vr.cone_mask(head, rot, wrists).tolist() == [[[False, True]]]


def test_mixture_shape_and_spread() -> None:
    rng = np.random.default_rng(3)
    n, t = 600, 40
    head = np.zeros((n, t, 3))
    rot = np.broadcast_to(np.eye(3), (n, t, 3, 3))
    wrists = np.broadcast_to(np.array([[0.4, 0.2, -0.3], [0.4, -0.2, -0.3]]), (n, t, 2, 3))
    vis = vr.sample_mixed(head, rot, wrists, rng)
    assert vis.shape == (n, t, 2)
    share = vis.mean(1)  # (n, 2): some never seen, some always, some in between
    assert (share == 0).any() and (share == 1).any() and ((share > 0.2) & (share < 0.8)).any()
