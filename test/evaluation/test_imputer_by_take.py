"""imputer-by-take: the per-take split of invisible-frame errors on cases with known answers, and
the command on synthetic windows with the committed imputer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.evaluation.imputer_by_take import main, ranked, split_by_take

MODEL = Path(__file__).resolve().parents[2] / "models" / "hand_imputer"


def test_never_seen_and_anchored_frames_and_takes() -> None:
    vis = np.zeros((3, 4, 2), bool)
    vis[0, 0, 0] = True  # window 0, left hand: seen once, so its 3 other frames are anchored
    err_a = np.ones((3, 4, 2))
    err_b = np.ones((3, 4, 2))
    err_b[0, :, 0] = 3.0  # worse on the anchored frames of take "x" only
    err_b[2] = 0.5  # better everywhere in take "y"
    cell = split_by_take({"a": err_a, "b": err_b}, vis, np.array(["x", "x", "y"]))
    assert cell["invisible_frames"] == 23 and cell["never_seen_frames"] == 20
    assert cell["models"]["a"] == {"all_cm": 1.0, "never_seen_cm": 1.0, "anchored_cm": 1.0}
    b = cell["models"]["b"]
    assert b["anchored_cm"] == 3.0 and b["never_seen_cm"] == pytest.approx((12 + 8 * 0.5) / 20)
    x, y = cell["takes"]
    counts = (x["take"], x["windows"], x["invisible_frames"], x["never_seen_frames"])
    assert counts == ("x", 2, 15, 12)
    assert x["b"]["anchored_cm"] == 3.0 and x["b"]["all_cm"] == pytest.approx((9 + 12) / 15)
    assert y["b"] == {"all_cm": 0.5, "never_seen_cm": 0.5, "anchored_cm": None}
    order = [r["take"] for _, r in ranked(cell, "b", "a")]
    assert order == ["y", "x"]  # worst last


def test_the_command_writes_every_cell(tmp_path: Path) -> None:
    out = tmp_path / "t.json"
    main(["--model", str(MODEL), "--against", str(MODEL), "--data", "synthetic",
          "--synthetic-n", "8", "--subsets", "val", "--regimes", "cone90", "random35",
          "--out", str(out)])  # fmt: skip
    result = json.loads(out.read_text())
    assert set(result["cells"]) == {"val/cone90", "val/random35"}
    cell = result["cells"]["val/random35"]
    assert cell["windows"] == 8 and cell["invisible_frames"] > 0
    same = cell["models"]["model"]
    assert same == cell["models"]["against"]  # one model against itself: no change
