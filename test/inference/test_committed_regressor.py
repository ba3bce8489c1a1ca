"""The committed models/body_regressor loads through load_body_generator, matches its JSON and
gives finite, deterministic bodies with the head joint on the headset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsposer_ros import skeleton
from dsposer_ros.inference.body_generator import default_offsets, load_body_generator
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.training.body_data import synthetic_takes

MODEL = Path(__file__).resolve().parents[2] / "models" / "body_regressor"


@pytest.fixture(scope="module")
def generator():
    if not (MODEL / "body_generator.json").exists():
        pytest.skip("models/body_regressor not present")
    return load_body_generator(MODEL, threads=1)  # checks the graph's sha256


def test_config_describes_the_model(generator) -> None:
    meta = generator.meta
    assert generator.kind == meta["kind"] == "regression"
    assert meta["window"] == 40 and meta["cond_dim"] == 62 and meta["body_dim"] == 132
    assert meta["parity"]["max_abs_body"] < 1e-4
    assert default_offsets(meta).shape == (22, 3)
    assert generator.guidance == "mean"
    assert (MODEL / "model_card.md").exists() and (MODEL / "body_metrics_test.json").exists()


def test_generates_deterministic_bodies_on_the_headset(generator) -> None:
    (_, joints, rot6d, head), *_ = synthetic_takes(1, 40, seed=2)
    wrists = list(skeleton.WRISTS)
    mean = np.concatenate([joints[:, wrists], rot6d[:, wrists]], axis=-1)[None]
    var = np.full(mean.shape, 1e-3)
    imputed = ImputedHands(mean, var, var, np.ones(mean.shape[:-1], bool))
    offsets = default_offsets(generator.meta)[None]
    a = generator.generate(head[None], imputed, offsets)
    b = generator.generate(head[None], imputed, offsets)
    assert np.isfinite(a.joints_m).all() and np.array_equal(a.joints_m, b.joints_m)
    assert np.abs(a.joints_m[0, :, skeleton.HEAD] - head[:, 12:15]).max() < 1e-5
    assert np.all(a.position_std_m == 0) and a.rotations.shape == (1, 40, 22, 3, 3)
