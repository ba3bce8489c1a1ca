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
from dsposer_ros.training.synthetic import make_windows


def tiny_model(out: Path) -> Path:
    torch = pytest.importorskip("torch")
    from dsposer_ros.inference.hand_window import CanonicalisationConfig
    from dsposer_ros.training.export_imputer import JSON_NAME, ONNX_NAME, export_onnx, metadata
    from dsposer_ros.training.imputer_model import HandImputer, ImputerConfig
    from dsposer_ros.training.train_imputer import fit_normalisation

    torch.manual_seed(0)
    cfg = ImputerConfig(window=40, n_members=2, d_model=16, n_heads=2, n_enc_layers=1,
                        d_dec=16, n_dec_layers=1)
    w = make_windows(64, 40, 9, seed=0)
    canon = CanonicalisationConfig()
    norm = fit_normalisation((w.head, w.hands, w.visible), canon)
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
          "test", "--out", str(out), "--fit-scale-on", "val", "--write-scale"])
    m = json.loads((out / "metrics.json").read_text())
    assert (out / "imputation_uncertainty.png").stat().st_size > 10_000
    assert "| mae_ensemble |" in (out / "metrics.md").read_text()
    errs = m["position_error_cm"]["invisible_all"]
    assert set(errs) == {"mae_ensemble", "linear_interpolation", "hold_last_value",
                         "head_relative_mean"}
    assert m["position_error_cm"]["visible"]["linear_interpolation"] == pytest.approx(0.0)
    assert 0 < m["calibration_raw"]["total_within_2sigma"] <= 1
    assert m["variance_scale"] > 0
    stored = json.loads((model / "hand_imputer.json").read_text())
    assert stored["variance_scale"] == pytest.approx(m["variance_scale"])


def test_head_relative_baseline_recovers_a_fixed_offset() -> None:
    w = make_windows(10, 20, 9, seed=3)
    off = np.array([[0.1, 0.3, -0.5], [0.1, -0.3, -0.5]])
    rebuilt = head_relative_baseline(w.head.astype(np.float64), off, 0)
    np.testing.assert_allclose(fit_head_relative_offsets(w.head, rebuilt, 0), off, atol=1e-6)
