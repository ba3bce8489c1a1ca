"""Known answers for the imputation metrics and baselines."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros.evaluation.metrics import (
    gaussian_nll,
    hold_last_value,
    linear_interpolation,
    mean_error_cm,
    position_error_cm,
    sigma_coverage,
    variance_scale_for_coverage,
)


def test_position_error_cm() -> None:
    pred = np.array([[0.0, 0.0, 0.0], [0.03, 0.04, 0.0]])
    true = np.zeros((2, 3))
    np.testing.assert_allclose(position_error_cm(pred, true), [0.0, 5.0])
    assert mean_error_cm(pred, true, np.array([False, True])) == pytest.approx(5.0)
    assert np.isnan(mean_error_cm(pred, true, np.array([False, False])))


def test_linear_interpolation_and_hold() -> None:
    v = np.array([[0.0], [9.0], [9.0], [3.0], [9.0], [9.0]])
    vis = np.array([False, True, False, True, False, False])
    # frame 0: before the first visible -> hold 9; frame 2 halfway 9 -> 3; frames 4, 5 hold 3
    np.testing.assert_allclose(linear_interpolation(v, vis)[:, 0], [9, 9, 6, 3, 3, 3])
    np.testing.assert_allclose(hold_last_value(v, vis)[:, 0], [9, 9, 9, 3, 3, 3])
    v2 = np.array([[0.0], [0], [0], [0], [4.0]])
    vis2 = np.array([True, False, False, False, True])
    np.testing.assert_allclose(linear_interpolation(v2, vis2)[:, 0], [0, 1, 2, 3, 4])
    with pytest.raises(ValueError):
        linear_interpolation(v2, np.zeros(5, bool))


def test_sigma_coverage_and_nll_known_answers() -> None:
    pred = np.zeros((4, 1))
    true = np.array([[0.5], [1.5], [2.5], [-0.9]])
    var = np.ones((4, 1))
    where = np.ones(4, bool)
    assert sigma_coverage(pred, true, var, 1, where) == pytest.approx(0.5)
    assert sigma_coverage(pred, true, var, 2, where) == pytest.approx(0.75)
    assert gaussian_nll(np.zeros((1, 1)), np.zeros((1, 1)), np.ones((1, 1)),
                        np.ones(1, bool)) == pytest.approx(0.5 * np.log(2 * np.pi))


def test_gaussian_coverage_and_fitted_scale() -> None:
    rng = np.random.default_rng(0)
    true = rng.normal(0, 2.0, (200_000, 1))  # true sigma 2, claimed sigma 1
    pred, var, where = np.zeros_like(true), np.ones_like(true), np.ones(200_000, bool)
    assert sigma_coverage(pred, true, 4.0 * var, 2, where) == pytest.approx(0.954, abs=0.005)
    s = variance_scale_for_coverage(pred, true, var, where)
    assert s == pytest.approx(4.0, rel=0.03)
