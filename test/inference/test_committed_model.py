"""The committed models/hand_imputer loads and gives sane world-frame output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.evaluation.bench_imputer import synthetic_window
from dsposer_ros.inference.imputer import HandTrajectoryImputer

MODEL = Path(__file__).resolve().parents[2] / "models" / "hand_imputer"


@pytest.fixture(scope="module")
def imp() -> HandTrajectoryImputer:
    if not (MODEL / "hand_imputer.onnx").exists():
        pytest.skip("models/hand_imputer not present")
    return HandTrajectoryImputer.from_directory(MODEL)


def test_metadata_describes_the_model(imp: HandTrajectoryImputer) -> None:
    meta = json.loads((MODEL / "hand_imputer.json").read_text())
    assert meta["window"] == 40 and meta["hand_representation"] == "position_rot6d"
    assert meta["dimension_names"] == ["x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32"]
    assert meta["ensemble_size"] == imp.ensemble_size == 4
    assert max(meta["parity"]["max_abs_mean"], meta["parity"]["max_abs_var"]) < 1e-4
    assert (MODEL / "model_card.md").exists()


def test_output_is_plausible_for_a_walking_wearer(imp: HandTrajectoryImputer) -> None:
    head, hands, vis = synthetic_window(imp)
    out = imp.impute(head, hands, vis)
    assert np.isfinite(out.mean).all() and (out.aleatoric > 0).all()
    # hands stay within arm's reach of the head, below it on average
    d = np.linalg.norm(out.mean[..., :3] - head[:, None, 12:15], axis=-1)
    assert (d < 1.2).all()
    assert (out.mean[..., 2] < head[:, None, 14]).mean() > 0.8
    # left hand on the left (+y in the head's frame, which faces +x here)
    assert (out.mean[:, 0, 1] > out.mean[:, 1, 1]).mean() > 0.8


def test_beats_linear_interpolation_on_real_validation_windows(imp: HandTrajectoryImputer
                                                               ) -> None:
    """Quality guard on 300 Bandai validation windows (skipped without the data)."""
    from dsposer_ros.evaluation.imputation import interpolation_baselines

    try:
        from dsposer_ros.data.windows import load_windows

        w = load_windows("val")
    except Exception as err:  # data or cache not available on this machine
        pytest.skip(f"Bandai windows not available: {err}")
    sel = np.arange(0, len(w.head), max(1, len(w.head) // 300))
    head, hands, vis = w.head[sel], w.hands[sel], w.visible[sel]
    out = imp.impute_batch(head, hands, vis)
    err = np.linalg.norm(out.mean[..., :3] - hands[..., :3], axis=-1)
    lin, _, _ = interpolation_baselines(hands, vis, np.zeros_like(hands[..., :3]))
    anchored = vis.any(1)[:, None, :] & ~vis
    lin_err = np.linalg.norm(lin - hands[..., :3], axis=-1)
    assert err[anchored].mean() < 0.6 * lin_err[anchored].mean()
    assert err[vis].mean() < 0.12  # metres
