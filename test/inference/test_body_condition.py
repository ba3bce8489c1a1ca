"""The body generator's condition vectors: layout, guidance modes, invariance to the heading."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.errors import DataError
from dsposer_ros.geometry import matrix_to_rot6d, yaw_matrix
from dsposer_ros.inference.body_condition import (
    COND_DIM,
    HANDS,
    PRESENT,
    SPREAD,
    condition_features,
    dense_condition,
    dropout_keep,
    head_only_condition,
    select_variance,
)

T = 40


def _windows(n: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    head = np.zeros((n, T, 18))
    yaw = rng.uniform(-np.pi, np.pi, (n, T))
    head[..., 0:6] = matrix_to_rot6d(yaw_matrix(yaw))
    head[..., 6:12] = matrix_to_rot6d(np.broadcast_to(np.eye(3), (n, T, 3, 3)))
    head[..., 12:15] = rng.normal(0, 1, (n, T, 3)) + np.array([0, 0, 1.6])
    hands = rng.normal(0, 0.3, (n, T, 2, 9))
    hands[..., :3] += head[..., None, 12:15]
    var = rng.uniform(1e-4, 1e-2, (n, T, 2, 9))
    return head, hands, var


def test_layout_and_flags() -> None:
    head, hands, var = _windows()
    c = condition_features(head, hands, var, "mean")
    assert c.shape == (3, T, COND_DIM) and c.dtype == np.float32
    assert np.all(c[..., PRESENT] == 1.0)
    assert np.all(c[..., SPREAD] == 0.0)
    e = condition_features(head, hands, var, "embedding")
    assert np.allclose(e[..., :SPREAD.start], c[..., :SPREAD.start])
    assert np.all(e[..., SPREAD] < 0) and np.all(np.isfinite(e))


def test_position_only_hands_have_no_rotation_flags() -> None:
    head, hands, var = _windows()
    c = condition_features(head, hands[..., :3], var[..., :3], "mean")
    present = c[..., PRESENT].reshape(3, T, 2, 9)
    assert np.all(present[..., :3] == 1) and np.all(present[..., 3:] == 0)
    assert np.all(c[..., HANDS].reshape(3, T, 2, 9)[..., 3:] == 0)


def test_the_heading_and_place_of_the_wearer_do_not_matter() -> None:
    head, hands, var = _windows()
    a = condition_features(head, hands, var, "embedding")
    turn = yaw_matrix(np.array(1.1))
    shift = np.array([3.0, -2.0, 0.0])
    head2 = head.copy()
    head2[..., 0:3] = head[..., 0:3] @ turn.T
    head2[..., 3:6] = head[..., 3:6] @ turn.T
    head2[..., 12:15] = head[..., 12:15] @ turn.T + shift
    hands2 = hands.copy()
    hands2[..., 0:3] = hands[..., 0:3] @ turn.T + shift
    hands2[..., 3:6] = hands[..., 3:6] @ turn.T
    hands2[..., 6:9] = hands[..., 6:9] @ turn.T
    var2 = var.copy()  # an isotropic-in-xy variance is unchanged by the turn
    var2[..., 1] = var2[..., 0]
    var2[..., 4], var2[..., 7] = var2[..., 3], var2[..., 6]
    a = condition_features(head, hands, var2, "embedding")
    b = condition_features(head2, hands2, var2, "embedding")
    assert np.allclose(a, b, atol=1e-5)


def test_sampling_follows_the_variance() -> None:
    head, hands, var = _windows(n=1)
    head, hands = np.repeat(head, 2000, 0), np.repeat(hands, 2000, 0)
    var = np.full(hands.shape, 0.04)
    c = condition_features(head, hands, var, "sample", np.random.default_rng(1))
    m = condition_features(head, hands, var, "mean")
    spread = (c[..., HANDS] - m[..., HANDS]).std()
    assert spread == pytest.approx(0.2, rel=0.05)


def test_dropout_drops_the_most_uncertain_values() -> None:
    var = np.linspace(0.0, 1.0, T)[:, None, None] * np.ones((T, 2, 9))
    keep = np.mean([dropout_keep(var, np.random.default_rng(s)) for s in range(200)], axis=0)
    assert keep[0].min() == 1.0  # the least uncertain frame is always kept
    assert keep[-1].max() == 0.0  # the most uncertain never
    assert keep[T // 2].mean() == pytest.approx(0.5, abs=0.1)


def test_rows_without_uncertainty() -> None:
    head, hands, _ = _windows()
    assert np.all(head_only_condition(head)[..., HANDS.start :] == 0)
    d = dense_condition(head, hands)
    assert np.all(d[..., PRESENT] == 1)


def test_bad_shapes_and_names_are_errors() -> None:
    head, hands, var = _windows()
    with pytest.raises(DataError):
        condition_features(head, hands[:, :10], var[:, :10])
    with pytest.raises(DataError):
        condition_features(head, hands, var, "guess")  # type: ignore[arg-type]
    with pytest.raises(DataError):
        select_variance(var, var, "both")  # type: ignore[arg-type]
    assert np.array_equal(select_variance(var, 2 * var, "total"), 3 * var)
