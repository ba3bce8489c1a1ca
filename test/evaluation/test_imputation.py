"""Evaluation CLI end to end on synthetic windows with an untrained tiny ensemble."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.evaluation.imputation import (
    fit_head_relative_offsets,
    head_relative_baseline,
    main,
)
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.training.synthetic import make_windows


def tiny_model(out: Path) -> Path:
    torch = pytest.importorskip("torch")
    from dsposer_ros.inference.hand_window import CanonicalisationConfig
    from dsposer_ros.training.export_imputer import JSON_NAME, ONNX_NAME, export_onnx, metadata
    from dsposer_ros.training.imputer_data import fit_preparation
    from dsposer_ros.training.imputer_model import HandImputer, ImputerConfig

    torch.manual_seed(0)
    cfg = ImputerConfig(window=40, n_members=2, d_model=16, n_heads=2, n_enc_layers=1,
                        d_dec=16, n_dec_layers=1)
    w = make_windows(64, 40, 9, seed=0)
    canon = CanonicalisationConfig()
    norm = fit_preparation(w.head, w.hands, canon).norm
    out.mkdir()
    export_onnx(HandImputer(cfg).eval(), out / ONNX_NAME)
    ckpt = {"model_config": cfg.to_dict(), "normalisation": norm.to_dict(), "step": 0,
            "canonicalisation": canon.to_dict(), "train_args": {}, "hand_repr": "position_rot6d"}
    (out / JSON_NAME).write_text(json.dumps(metadata(ckpt, out / ONNX_NAME)))
    return out


def test_cli_writes_metrics_table_and_figure(tmp_path: Path) -> None:
    model = tiny_model(tmp_path / "model")
    out = tmp_path / "eval"
    main(["--model", str(model), "--data", "synthetic", "--synthetic-n", "48", "--split",
          "test", "--out", str(out), "--fit-scale-on", "val", "--write-scale",
          "--subsets", "test", "heldout", "--regimes", "cone90", "random35",
          "--head-regressor", str(tmp_path / "absent")])
    m = json.loads((out / "metrics.json").read_text())
    assert (out / "imputation_uncertainty.png").stat().st_size > 10_000
    assert "| mae_ensemble |" in (out / "metrics.md").read_text()
    errs = m["position_error_cm"]["invisible_all"]
    assert set(errs) == {"mae_ensemble", "linear_interpolation", "hold_last_value",
                         "head_relative_mean"}
    assert m["position_error_cm"]["visible"]["linear_interpolation"] == pytest.approx(0.0)
    assert 0 < m["calibration_raw"]["total_within_2sigma"] <= 1
    assert m["variance_scale"] > 0
    assert [(c["subset"], c["regime"]) for c in m["cells"]] == [
        ("test", "cone90"), ("test", "random35"), ("heldout", "cone90"), ("heldout", "random35")]
    cell = m["cells"][1]
    assert 0.2 < cell["visible_share"] < 0.5
    assert set(cell["invisible_cm"]) == {"model", "linear_interpolation", "hold_last_value",
                                         "head_relative_mean", "head_relative_interpolation"
                                         }  # no head-only model given
    # the strongest training-free baseline counts in model / best
    best = min(v for k, v in cell["invisible_cm"].items() if k != "model")
    assert cell["model_over_best_baseline"] == pytest.approx(cell["invisible_cm"]["model"] / best)
    stored = json.loads((model / "hand_imputer.json").read_text())
    assert stored["variance_scale"] == pytest.approx(m["variance_scale"])
    # the default calibration is by predicted variance; it is stored, loaded and reported
    assert stored["variance_calibration"] == m["variance_calibration"]
    assert HandTrajectoryImputer.from_directory(model).calibration is not None
    fit = m["variance_calibration_fit"]["two_fold_coverage_2sigma"]
    assert set(fit) == {"cone90/all", "random35/all"}
    assert "by predicted variance" in (out / "metrics.md").read_text()
    main(["--model", str(model), "--data", "synthetic", "--synthetic-n", "48", "--out",
          str(tmp_path / "eval_scale"), "--fit-scale-on", "val", "--write-scale",
          "--calibration", "scale", "--subsets", "test", "--regimes", "cone90",
          "--head-regressor", str(tmp_path / "absent")])
    assert "variance_calibration" not in json.loads((model / "hand_imputer.json").read_text())


def test_head_relative_baseline_recovers_a_fixed_offset() -> None:
    w = make_windows(10, 20, 9, seed=3)
    off = np.array([[0.1, 0.3, -0.5], [0.1, -0.3, -0.5]])
    rebuilt = head_relative_baseline(w.head.astype(np.float64), off, 0)
    np.testing.assert_allclose(fit_head_relative_offsets(w.head, rebuilt, 0), off, atol=1e-6)


def test_cell_known_answers_with_a_model_that_publishes_its_prior(tmp_path: Path) -> None:
    """An untrained residual model publishes its prior: linear interpolation wherever the hand
    was seen in the window. So next to observations its error is interpolation's, and on
    observed frames it is zero."""
    from inference.conftest import build_tiny_model

    from dsposer_ros.evaluation.generalisation import (
        Baselines,
        evaluate_cell,
        regime_visibility,
        windows_from_features,
    )
    from dsposer_ros.inference.imputer import HandTrajectoryImputer

    model = build_tiny_model(tmp_path / "m", hand_dim=3, window=40, perturb=False)
    imp = HandTrajectoryImputer.from_directory(model)
    w = make_windows(40, 40, 3, seed=11)
    ev = windows_from_features(w.head, w.hands)
    vis = regime_visibility("random70", ev, seed=0)
    cell = evaluate_cell(imp, Baselines.fit(ev, 0, None), ev, vis, 1.0)
    near = cell["near_observation_cm"]
    assert cell["near_frames"] > 0 and 0.6 < cell["visible_share"] < 0.8
    assert near["model"] == pytest.approx(near["linear_interpolation"], abs=1e-3)
    assert cell["observed_cm"]["max"] < 1e-3
    if vis.any(1).all():  # every hand seen somewhere: the model is interpolation everywhere
        assert cell["model_over_linear"] == pytest.approx(1.0, abs=1e-4)
    # the best training-free baseline is at least as good as linear interpolation; on this
    # wearer (synthetic: hands move with the head) interpolating relative to the head is better
    e = cell["invisible_cm"]
    assert cell["model_over_best_trivial"] >= cell["model_over_linear"] - 1e-9
    assert e["head_relative_interpolation"] < e["linear_interpolation"]
    assert near["head_relative_interpolation"] < near["linear_interpolation"]
