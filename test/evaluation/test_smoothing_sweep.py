"""sweep-smoothing: settings parsed, the choice under the jitter limit, the same streams scored as
evaluate-body's live rows."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.evaluation.body_live import LIVE_SMOOTHING, live_smoothing
from dsposer_ros.evaluation.smoothing_sweep import choose, main, parse_setting

REPO = Path(__file__).resolve().parents[2]


def test_settings() -> None:
    assert parse_setting("off") is None
    assert parse_setting("1:2:5") == (1.0, 2.0, 5.0)
    assert parse_setting("0.5:8") == (0.5, 8.0, 5.0)
    for bad in ("1", "1:2:3:4", "-1:2", "a:b"):
        with pytest.raises(ValueError):
            parse_setting(bad)


def test_the_live_rows_smooth_as_config_live_yaml_says(tmp_path: Path) -> None:
    assert LIVE_SMOOTHING == live_smoothing(REPO / "config/live.yaml")
    other = tmp_path / "live.yaml"
    other.write_text("body_generator:\n  ros__parameters:\n    smoothing_min_cutoff_hz: 0.5\n")
    assert live_smoothing(other) == (0.5, 2.0, 5.0)  # the node's defaults for the rest
    other.write_text("body_generator:\n  ros__parameters:\n    smoothing_min_cutoff_hz: 0.0\n")
    assert live_smoothing(other) is None


def test_the_least_error_within_the_jitter_limit_is_chosen() -> None:
    scores = {
        "off": {"mpjpe_cm": 2.0, "jitter": 3.0, "jitter_gt": 1.0},  # best, but flickers
        "1:2:5": {"mpjpe_cm": 2.4, "jitter": 1.2, "jitter_gt": 1.0},
        "2:8:5": {"mpjpe_cm": 2.2, "jitter": 1.9, "jitter_gt": 1.0},
    }
    assert choose(scores, 2.0) == "2:8:5"
    assert choose(scores, 1.5) == "1:2:5"
    assert choose(scores, 4.0) == "off"
    assert choose(scores, 1.0) is None


def test_a_quick_sweep_on_the_committed_models(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    current = ":".join(f"{v:g}" for v in LIVE_SMOOTHING)
    main(["--generator", str(REPO / "models/body_regressor"),
          "--regressor", str(REPO / "models/body_regressor"),
          "--imputer", str(REPO / "models/hand_imputer"),
          "--vqvae", str(REPO / "models/body_vqvae"),
          "--rows", "regression_live", "--max-windows", "6", "--threads", "1",
          "--settings", "off", current, "20:0:5", "--out", str(out)])  # fmt: skip
    result = json.loads(out.read_text())
    scores = result["scores"]["regression_live"]
    assert set(scores) == {"off", current, "20:0:5"}
    gt = {m["jitter_gt"] for m in scores.values()}
    assert len(gt) == 1 and gt.pop() > 0  # one ground truth for every setting
    # smoothing trades error for jitter; a 20 Hz cutoff at 30 fps barely smooths
    assert scores[current]["jitter"] < scores["off"]["jitter"]
    assert abs(scores["20:0:5"]["mpjpe_cm"] - scores["off"]["mpjpe_cm"]) < abs(
        scores[current]["mpjpe_cm"] - scores["off"]["mpjpe_cm"]
    )
    assert result["chosen"]["regression_live"] in scores
    takes = scores["off"]["jitter_ratio_takes"]
    assert 0 < takes["p50"] <= takes["p90"] <= takes["max"]
    assert np.isfinite(result["seconds"])


def test_take_ratios_are_each_takes_own() -> None:
    from dsposer_ros.evaluation.smoothing_sweep import take_ratio_quantiles

    # take a: 2 windows, jitter 3 over 1 (3x); take b: jitter 1 over 1 (1x)
    m = {"jitter": np.array([2.0, 4.0, 1.0]), "jitter_gt": np.array([1.0, 1.0, 1.0])}
    q = take_ratio_quantiles(m, np.array(["a", "a", "b"]))
    assert q["max"] == 3.0 and q["p50"] == 2.0 and abs(q["p90"] - 2.8) < 1e-9
