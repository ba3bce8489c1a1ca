"""The calibration by predicted variance: known answers, balance, monotonicity, the imputer."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.inference.variance_calibration import (
    VarianceCalibration,
    balanced_weights,
    position_variance_key,
    scale_factor,
    weighted_quantile,
)


def test_weighted_quantile_and_balanced_weights() -> None:
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert weighted_quantile(x, np.ones(4), 0.5) == 2.0
    assert weighted_quantile(x, np.array([0.0, 0.0, 0.0, 1.0]), 0.5) == 4.0
    w = balanced_weights(np.array(["a"] * 9 + ["b"]))
    assert w[:9].sum() == pytest.approx(w[9]) and w.sum() == pytest.approx(10)


def _gaussian_z(rng: np.random.Generator, n: int, true_scale: float) -> np.ndarray:
    # |error| / sqrt(raw) where error ~ N(0, true_scale * raw)
    return np.abs(rng.normal(0.0, np.sqrt(true_scale), n))


def test_fit_recovers_scales_that_differ_with_the_variance() -> None:
    rng = np.random.default_rng(0)
    small, large = 1e-4 * rng.uniform(1, 2, 40_000), 1e-2 * rng.uniform(1, 2, 40_000)
    z = np.concatenate([_gaussian_z(rng, 40_000, 4.0), _gaussian_z(rng, 40_000, 9.0)])
    cal = VarianceCalibration.fit(z, np.concatenate([small, large]), np.zeros(80_000), bins=4)
    assert cal.scale_at(1.5e-4) == pytest.approx(4.0, rel=0.05)
    assert cal.scale_at(1.5e-2) == pytest.approx(9.0, rel=0.05)
    # beyond the ends the scale is held
    assert cal.scale_at(1e-9) == pytest.approx(cal.scales[0])
    assert cal.scale_at(1.0) == pytest.approx(cal.scales[-1])
    # the fitted factors bring each regime's ±2σ to 95.4 %
    for key, zz in ((small, z[:40_000]), (large, z[40_000:])):
        assert np.mean(zz <= 2 * np.sqrt(cal.scale_at(key))) == pytest.approx(0.954, abs=0.01)


def test_sources_weigh_the_same_whatever_their_size() -> None:
    rng = np.random.default_rng(1)
    n_a, n_b = 2_000, 18_000  # a is under-confident-looking (needs scale 4), b needs 1
    z = np.concatenate([_gaussian_z(rng, n_a, 4.0), _gaussian_z(rng, n_b, 1.0)])
    groups = np.array(["a"] * n_a + ["b"] * n_b)
    key = np.full(z.size, 1e-3) * rng.uniform(1, 1.01, z.size)
    cal = VarianceCalibration.fit(z, key, groups, bins=1)
    cover = [np.mean(z[groups == g] <= 2 * np.sqrt(cal.scales[0])) for g in ("a", "b")]
    assert np.mean(cover) == pytest.approx(0.954, abs=0.01)
    pooled = VarianceCalibration.fit(z, key, np.zeros(z.size), bins=1)
    assert cal.scales[0] > 1.5 * pooled.scales[0]


def test_a_larger_raw_variance_never_publishes_a_smaller_one() -> None:
    rng = np.random.default_rng(2)
    keys = np.concatenate([np.full(5_000, 1e-4), np.full(5_000, 4e-4), np.full(5_000, 9e-4)])
    keys = keys * rng.uniform(1, 1.05, keys.size)
    z = np.concatenate([_gaussian_z(rng, 5_000, s) for s in (1.0, 9.0, 0.5)])  # drops at the top
    cal = VarianceCalibration.fit(z, keys, np.zeros(z.size), bins=3)
    grid = np.geomspace(1e-5, 1e-2, 500)
    published = grid * cal.scale_at(grid)
    assert (np.diff(published) >= -1e-15).all()
    assert cal.scales[2] * cal.centres_m2[2] == pytest.approx(cal.scales[1] * cal.centres_m2[1])


def test_factor_is_per_frame_and_hand_from_the_position_variance() -> None:
    cal = VarianceCalibration((1e-4, 1e-2), (2.0, 0.5))
    total = np.zeros((3, 2, 9))
    total[..., :3] = 1e-4
    total[:, 1, :3] = 1e-2
    total[..., 3:] = 7.0  # rotation variances do not pick the factor
    f = cal.factor(total)
    assert f.shape == (3, 2, 1)
    np.testing.assert_allclose(f[:, 0, 0], 2.0)
    np.testing.assert_allclose(f[:, 1, 0], 0.5)
    assert position_variance_key(total).shape == (3, 2, 1)
    assert scale_factor(0.7, total) == 0.7


def test_round_trip_and_refusals() -> None:
    cal = VarianceCalibration((1e-4, 1e-3), (0.5, 1.5))
    assert VarianceCalibration.from_dict(json.loads(json.dumps(cal.to_dict()))) == cal
    with pytest.raises(ValueError, match="unknown"):
        VarianceCalibration.from_dict({"kind": "isotonic", "centres_m2": [1], "scales": [1]})
    for centres, scales in (((1e-3, 1e-4), (1, 1)), ((1e-4,), (-1,)), ((), ()), ((1,), (1, 2))):
        with pytest.raises(ValueError):
            VarianceCalibration(centres, scales)


def test_the_imputer_applies_a_stored_calibration(tiny_model_dir: Path, tmp_path: Path,
                                                  windows: tuple) -> None:
    head, hands, vis = (x[6] for x in windows)
    ref = HandTrajectoryImputer.from_directory(tiny_model_dir).impute(head, hands, vis)
    raw_total = (ref.aleatoric + ref.epistemic) / HandTrajectoryImputer.from_directory(
        tiny_model_dir).variance_scale
    key = position_variance_key(raw_total)
    cal = VarianceCalibration((float(np.quantile(key, 0.2)), float(np.quantile(key, 0.8))),
                              (3.0, 0.5))
    calibrated = tmp_path / "calibrated"
    shutil.copytree(tiny_model_dir, calibrated)
    meta = json.loads((calibrated / "hand_imputer.json").read_text())
    meta["variance_calibration"] = cal.to_dict()
    (calibrated / "hand_imputer.json").write_text(json.dumps(meta))
    out = HandTrajectoryImputer.from_directory(calibrated).impute(head, hands, vis)
    np.testing.assert_allclose(out.mean, ref.mean)
    want = cal.factor(raw_total) * raw_total
    np.testing.assert_allclose(out.aleatoric + out.epistemic, want, rtol=1e-9)
    meta["variance_calibration"] = {"kind": "binned_by_predicted_variance",
                                    "centres_m2": [2e-4, 1e-4], "scales": [1, 1]}
    (calibrated / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="bad metadata"):
        HandTrajectoryImputer.from_directory(calibrated)
