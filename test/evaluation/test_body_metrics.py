"""Known answers for the body metrics and their confidence intervals."""

from __future__ import annotations

import numpy as np
import pytest

from dsposer_ros import skeleton
from dsposer_ros.evaluation.body_metrics import (
    ROW_KEYS,
    Z_95,
    hand_pe_cm,
    jitter,
    lower_pe_cm,
    mean_ci95,
    mpjpe_cm,
    mpjre_deg,
    mpjre_geodesic_deg,
    mpjve_cm_s,
    summarise,
    upper_pe_cm,
    window_metrics,
)
from dsposer_ros.geometry import axis_rotation

J = skeleton.NUM_JOINTS


def _identity_rot(n: int, t: int) -> np.ndarray:
    return np.broadcast_to(np.eye(3), (n, t, J, 3, 3)).copy()


def test_position_errors_by_joint_group() -> None:
    true = np.zeros((2, 5, J, 3))
    pred = true.copy()
    pred[0, :, :, 0] = 0.03  # window 0: every joint 3 cm off
    pred[1, :, list(skeleton.WRISTS), 2] = 0.10  # window 1: only the wrists, 10 cm
    np.testing.assert_allclose(mpjpe_cm(pred, true), [3.0, 10.0 * 2 / J])
    np.testing.assert_allclose(hand_pe_cm(pred, true), [3.0, 10.0])
    n_upper = len(skeleton.UPPER_BODY)
    np.testing.assert_allclose(upper_pe_cm(pred, true), [3.0, 10.0 * 2 / n_upper])
    np.testing.assert_allclose(lower_pe_cm(pred, true), [3.0, 0.0])
    assert set(skeleton.WRISTS) <= set(skeleton.UPPER_BODY)


def test_velocity_error_and_jitter() -> None:
    fps = 30.0
    t = np.arange(10, dtype=np.float64)
    true = np.zeros((1, 10, J, 3))
    pred = np.zeros((1, 10, J, 3))
    pred[..., 0] = (0.01 * t)[None, :, None]  # drifts 1 cm per frame = 30 cm/s
    np.testing.assert_allclose(mpjve_cm_s(pred, true, fps), [30.0])
    np.testing.assert_allclose(mpjpe_cm(pred, true), [0.045 * 100])
    np.testing.assert_allclose(jitter(pred, fps), [0.0], atol=1e-9)  # linear: no jerk
    cubic = np.zeros((1, 10, J, 3))
    cubic[..., 2] = (t**3)[None, :, None] * 1e-3  # third difference 6e-3 m per frame^3
    np.testing.assert_allclose(jitter(cubic, fps), [6e-3 * fps**3 / 100])


def test_rotation_errors() -> None:
    n, t = 1, 4
    true = _identity_rot(n, t)
    pred = true.copy()
    # rotate the left elbow's local frame (and so its children) by 30 deg about z
    elbow = skeleton.JOINT_INDEX["left_elbow"]
    r = axis_rotation("z", np.deg2rad(30.0))
    sub = [elbow] + [j for j in range(J) if skeleton.PARENTS[j] == elbow]  # elbow and wrist
    pred[:, :, sub] = r
    # local: elbow 30 deg about z (one of 3 components), wrist local identity
    np.testing.assert_allclose(mpjre_deg(pred, true), [30.0 / (21 * 3)])
    np.testing.assert_allclose(mpjre_geodesic_deg(pred, true), [30.0 * len(sub) / J])
    # a rotation of the root alone changes no local rotation
    root = true.copy()
    root[:, :, :] = axis_rotation("x", np.deg2rad(50.0))
    np.testing.assert_allclose(mpjre_deg(root, true), [0.0], atol=1e-9)
    np.testing.assert_allclose(mpjre_geodesic_deg(root, true), [50.0])


def test_mpjre_wraps_to_pi() -> None:
    true = _identity_rot(1, 1)
    pred = true.copy()
    knee = skeleton.JOINT_INDEX["left_knee"]
    ankle_etc = [knee, skeleton.JOINT_INDEX["left_ankle"], skeleton.JOINT_INDEX["left_foot"]]
    pred[:, :, ankle_etc] = axis_rotation("y", np.deg2rad(170.0))
    true[:, :, ankle_etc] = axis_rotation("y", np.deg2rad(-170.0))
    # axis-angle components 170 deg vs -170 deg differ by 340, wrapped to 20 deg
    np.testing.assert_allclose(mpjre_deg(pred, true), [20.0 / 63], rtol=1e-6)


def test_mean_ci95_over_groups() -> None:
    values = np.array([1.0, 3.0, 10.0, 10.0, 10.0, 6.0])
    groups = np.array(["a", "a", "b", "b", "b", "c"])
    means = np.array([2.0, 10.0, 6.0])
    mean, half = mean_ci95(values, groups)
    assert mean == pytest.approx(6.0)
    assert half == pytest.approx(Z_95 * means.std(ddof=1) / np.sqrt(3))
    mean, half = mean_ci95(values)
    assert mean == pytest.approx(values.mean())
    assert half == pytest.approx(Z_95 * values.std(ddof=1) / np.sqrt(6))
    assert np.isnan(mean_ci95(np.array([1.0]))[1])
    assert np.isnan(mean_ci95(np.array([]))[0])


def test_row_has_the_table_keys() -> None:
    rng = np.random.default_rng(0)
    true = rng.normal(size=(6, 8, J, 3))
    pred = true + 0.01
    rot = _identity_rot(6, 8)
    per = window_metrics(pred, true, rot, rot, 30.0)
    row = summarise(per, np.array([0, 0, 1, 1, 2, 2]))
    for key in ROW_KEYS:
        assert key in row and f"{key}_ci95" in row
    assert row["mpjpe_cm"] == pytest.approx(100 * np.sqrt(3) * 0.01, rel=1e-6)
    assert row["mpjpe_cm_ci95"] == pytest.approx(0.0, abs=1e-6)
    assert row["windows"] == 6 and row["groups"] == 3
    assert row["mpjre_deg"] == 0.0
