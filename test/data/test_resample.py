"""Resampling onto the 30 fps grid: exact subsampling, interpolation error bounds, slerp, flags."""

import numpy as np
import pytest

from dsposer_ros.data import resample
from dsposer_ros.geometry import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix


def random_rotations(n: int, seed: int = 0) -> np.ndarray:
    return axis_angle_to_matrix(np.random.default_rng(seed).normal(size=(n, 3)))


@pytest.mark.parametrize(("source_fps", "step"), [(120.0, 4), (60.0, 2), (30.0, 1)])
def test_integer_ratios_subsample_exactly(source_fps: float, step: int) -> None:
    n = 241
    values = np.random.default_rng(1).normal(size=(n, 4, 3))
    rots = random_rotations(n)
    flags = np.arange(n) % 3 == 0
    r = resample.uniform(n, source_fps)
    assert r.num_frames == len(range(0, n, step))
    np.testing.assert_array_equal(r.linear(values), values[::step])
    np.testing.assert_array_equal(r.rotations(rots), rots[::step])
    np.testing.assert_array_equal(r.nearest(flags), flags[::step])


@pytest.mark.parametrize(
    ("n", "source_fps"), [(480, 120.0), (241, 120.0), (100, 60.0), (50, 25.0), (7, 30.0)]
)
def test_length_in_seconds_is_kept(n: int, source_fps: float) -> None:
    m = resample.uniform(n, source_fps).num_frames
    span = (n - 1) / source_fps
    assert (m - 1) / 30 <= span + 1e-9 < m / 30  # no extrapolation, no frame missing


def test_linear_within_interpolation_error() -> None:
    f_hz, src = 1.3, 50.0
    t = np.arange(200) / src
    values = np.sin(2 * np.pi * f_hz * t)
    r = resample.uniform(len(t), src)
    truth = np.sin(2 * np.pi * f_hz * np.arange(r.num_frames) / 30)
    bound = (1 / src) ** 2 / 8 * (2 * np.pi * f_hz) ** 2  # h^2 / 8 max|f''|
    err = np.abs(r.linear(values) - truth)
    assert err.max() <= bound and err.max() > bound / 10  # really interpolated, not copied


def test_slerp_is_exact_for_a_constant_rate_turn() -> None:
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    omega, src = 3.0, 50.0  # rad/s
    t = np.arange(80) / src
    q = matrix_to_quat(axis_angle_to_matrix(np.outer(omega * t, axis)))
    q[1::2] *= -1  # the sign of a quaternion is arbitrary
    r = resample.uniform(len(t), src)
    truth = axis_angle_to_matrix(np.outer(omega * np.arange(r.num_frames) / 30, axis))
    np.testing.assert_allclose(quat_to_matrix(r.slerp(q)), truth, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r.slerp(q), axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(r.rotations(quat_to_matrix(q)), truth, atol=1e-12)


def test_nearest_takes_the_closer_sample() -> None:
    r = resample.resample_at(np.array([0.0, 1.0, 2.0]), np.array([0.2, 0.5, 0.7, 1.9]))
    np.testing.assert_array_equal(r.nearest(np.array([10, 11, 12])), [10, 11, 11, 12])


def test_jittered_kilohertz_timestamps_to_the_30_fps_grid() -> None:
    rng = np.random.default_rng(2)
    t = 0.0123 + np.arange(1000) * 1e-3 + rng.uniform(-2e-4, 2e-4, 1000)
    pos = np.stack([1.0 + 0.5 * t, -2.0 * t, np.full_like(t, 1.6)], -1)  # linear: exact
    frames, r = resample.to_grid(t, 30.0)
    assert frames[0] == 1 and frames[-1] == int(np.floor(t[-1] * 30))
    tk = frames / 30
    truth = np.stack([1.0 + 0.5 * tk, -2.0 * tk, np.full_like(tk, 1.6)], -1)
    np.testing.assert_allclose(r.linear(pos), truth, atol=1e-12)


def test_unknown_neighbours_and_queries_outside_the_span() -> None:
    values = np.array([[0.0], [1.0], [2.0], [np.nan], [4.0]])
    r = resample.resample_at(np.arange(5.0), np.array([2.0, 2.5, 4.0, -0.5, 4.5]))
    out = r.linear(values)[:, 0]
    assert out[0] == 2.0 and out[2] == 4.0  # on a sample: that sample, NaN beside it or not
    assert np.isnan(out[1]) and np.isnan(out[3]) and np.isnan(out[4])
    assert r.inside.tolist() == [True, True, True, False, False]
    with pytest.raises(ValueError, match="increase"):
        resample.resample_at(np.array([0.0, 0.0, 1.0]), np.array([0.5]))
    assert resample.uniform(0, 120.0).num_frames == 0
    assert resample.uniform(1, 120.0).num_frames == 1
