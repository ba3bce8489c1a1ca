"""dsposer evaluate-body: known answers (the true body scores 0), row assembly and gap recovered,
the JSON structure of a quick run on the committed models (skipped without the Bandai data)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.evaluation.body_generation import main, merge_rows, selected_rows
from dsposer_ros.evaluation.body_metrics import ROW_KEYS
from dsposer_ros.evaluation.body_rows import (
    ABLATIONS,
    ROW_ORDER,
    Models,
    TruthWindows,
    gap_recovered,
    row_metrics,
    summarise_rows,
)
from dsposer_ros.evaluation.body_table import finite_or_none, to_markdown
from dsposer_ros.inference.body_generator import assemble_bodies
from dsposer_ros.training.body_data import synthetic_takes

ROOT = Path(__file__).resolve().parents[2]
REGRESSOR = ROOT / "models" / "body_regressor"


def truth_windows(n: int = 3) -> TruthWindows:
    takes = synthetic_takes(n, 40, seed=5)
    joints = np.stack([t[1] for t in takes]).astype(np.float64)
    rot6d = np.stack([t[2] for t in takes]).astype(np.float64)
    head = np.stack([t[3] for t in takes]).astype(np.float64)
    wrists = list(skeleton.WRISTS)
    hands = np.concatenate([joints[:, :, wrists], rot6d[:, :, wrists]], axis=-1)
    pose = np.zeros((n, 40, 7))
    pose[..., 6] = 1.0
    return TruthWindows(head, hands, pose, joints, rot6d, np.array(["a", "b", "c"][:n]))


class Oracle:
    """A generator that knows the true body of every window (looked up by its head features)."""

    kind = "oracle"
    window = 40

    def __init__(self, w: TruthWindows) -> None:
        body = encode_body(w.joints, w.joint_rot6d, w.head).body
        self.bodies = {w.head[i].tobytes(): body[i] for i in range(len(w))}

    def _bodies(self, head: np.ndarray) -> np.ndarray:
        return np.stack([self.bodies[h.tobytes()] for h in head])

    def generate(self, head, imputed, offsets_m, rng=None, context=None, shift=0):
        return assemble_bodies(self._bodies(head)[None], offsets_m, head)

    def generate_head_only(self, head, offsets_m):
        return assemble_bodies(self._bodies(head)[None], offsets_m, head)


def test_the_true_body_through_the_metrics_scores_zero() -> None:
    w = truth_windows()
    oracle = Oracle(w)
    models = Models(Path("."), oracle, oracle, None, None, np.zeros((2, 9)))
    for row in ("dense_hands", "head_only"):
        per = row_metrics(row, models, w, None, None)
        for key in ("mpjpe_cm", "mpjve_cm_s", "hand_pe_cm", "upper_pe_cm", "lower_pe_cm"):
            assert np.all(per[key] < 1e-3), (row, key, per[key])
        assert np.all(per["mpjre_deg"] < 1e-3)
        assert np.allclose(per["jitter"], per["jitter_gt"], atol=1e-6)


def _per(mpjpe: float, n: int = 4) -> dict[str, np.ndarray]:
    v = np.full(n, mpjpe)
    return {k: v + (0.1 * np.arange(n) if k == "mpjpe_cm" else 0.0) for k in ROW_KEYS}


def test_rows_in_table_order_with_their_gap_recovered() -> None:
    per = {"dense_hands": _per(1.0), "dsposer": _per(1.5), "head_only": _per(3.0),
           "vqvae_recon": _per(0.5)}  # fmt: skip
    rows = summarise_rows(per, np.array(["a", "a", "b", "b"]))
    assert list(rows) == ["vqvae_recon", "head_only", "dsposer", "dense_hands"]
    for row in rows.values():
        assert {*ROW_KEYS, *(f"{k}_ci95" for k in ROW_KEYS)} <= set(row)
        assert row["groups"] == 2 and row["windows"] == 4
    assert math.isclose(rows["dsposer"]["gap_recovered"], 0.75)
    assert rows["head_only"]["gap_recovered"] == 0 and rows["dense_hands"]["gap_recovered"] == 1
    assert "gap_recovered" not in rows["vqvae_recon"]
    assert gap_recovered({"dsposer": rows["dsposer"]}) == {}
    sel = summarise_rows(per, np.array(["a", "a", "b", "b"]), np.array([True, True, False, False]))
    assert sel["dsposer"]["windows"] == 2


def test_selected_rows() -> None:
    assert selected_rows(["all"]) == list(ROW_ORDER)
    assert not set(selected_rows(["none"])) & set(ABLATIONS)
    assert "dsposer_dropout_total" in selected_rows(["dsposer_dropout_total"])
    assert "dsposer_sample_total" not in selected_rows(["dsposer_dropout_total"])
    with pytest.raises(ValueError, match="unknown ablations"):
        selected_rows(["dsposer_guess_total"])


def test_only_the_rows_asked_for_and_merging_them_into_a_table() -> None:
    assert selected_rows(["none"], ["dsposer_refined", "head_only"]) == ["head_only",
                                                                         "dsposer_refined"]
    with pytest.raises(ValueError, match="unknown rows"):
        selected_rows(["none"], ["dsposer_better"])
    rows = summarise_rows({"head_only": _per(3.0), "dense_hands": _per(1.0),
                           "dsposer": _per(2.0)}, None)  # fmt: skip
    table = {"split": "test", "seed": 0, "rows": rows,
             "by_regime": {"camera": {"rows": dict(rows)}}, "by_subset": {}}  # fmt: skip
    new_rows = summarise_rows({"dsposer_refined": _per(1.5)}, None)
    new = {"split": "test", "seed": 0, "rows": new_rows, "seconds": 1.0,
           "by_regime": {"camera": {"rows": new_rows}},
           "by_subset": {"heldout": {"rows": new_rows}}}  # fmt: skip
    merged = merge_rows(json.loads(json.dumps(table)), new)
    assert list(merged["rows"]) == ["head_only", "dsposer", "dsposer_refined", "dense_hands"]
    assert math.isclose(merged["rows"]["dsposer_refined"]["gap_recovered"], 0.75)
    assert "dsposer" in merged["by_regime"]["camera"]["rows"]  # kept
    assert "dsposer_refined" in merged["by_regime"]["camera"]["rows"]
    assert merged["by_subset"]["heldout"]["rows"] == new_rows  # a cell the table lacked
    assert merged["merged"][0]["rows"] == ["dsposer_refined"]
    with pytest.raises(ValueError, match="seed"):
        merge_rows(table, {**new, "seed": 1})


def test_json_without_nan_and_markdown() -> None:
    assert finite_or_none({"a": [float("nan"), 1.0], "b": float("inf")}) == {"a": [None, 1.0],
                                                                             "b": None}  # fmt: skip
    rows = summarise_rows({"head_only": _per(3.0), "dense_hands": _per(1.0)}, None)
    result = {"generator": "g", "generator_kind": "regression", "regressor": "r", "imputer": "i",
              "vqvae": "v", "window": 40, "stride": 20, "split": "test", "paper_regime": "cone90",
              "windows": 4, "hand_visible_share": 0.25, "rows": rows,
              "by_regime": {"camera": {"hand_visible_share": 0.5, "windows": 4, "rows": rows}},
              "by_subset": {"heldout": {"hand_visible_share": float("nan"), "rows": rows}},
              "skipped_rows": {"dsposer_embedding_total": "not trained"}}  # fmt: skip
    md = to_markdown(result)
    assert "| head_only | 3.15 ± " in md and "| dense_hands |" in md and "100%" in md
    assert "regime camera" in md and "Subset heldout" in md and "dsposer_embedding_total" in md


def test_quick_run_on_the_committed_models(tmp_path: Path) -> None:
    if not (REGRESSOR / "body_generator.json").exists():
        pytest.skip("models/body_regressor not committed")
    try:
        from dsposer_ros.data.windows import load_windows

        load_windows("val", window=40, stride=400)
    except Exception as err:  # data or cache not available on this machine
        pytest.skip(f"Bandai windows not available: {err}")
    out = tmp_path / "body_metrics_test.json"
    main(["--generator", str(REGRESSOR), "--regressor", str(REGRESSOR), "--max-windows", "3",
          "--ablations", "dsposer_sample_total", "dsposer_embedding_total",
          "--regimes", "cone90", "random35", "--subsets", "test-dataset-2", "heldout",
          "--threads", "1", "--out", str(out)])  # fmt: skip
    res = json.loads(out.read_text())
    assert out.with_suffix(".md").exists()
    meta = json.loads((REGRESSOR / "body_generator.json").read_text())
    expected = [r for r in ROW_ORDER if r not in ABLATIONS or r == "dsposer_sample_total"]
    expected.remove("dsposer_refined")  # a regressor has no refiner
    assert "no body refiner" in res["skipped_rows"]["dsposer_refined"]
    if "embedding" in meta["guidance_modes_trained"]:
        expected.insert(expected.index("regression"), "dsposer_embedding_total")
    else:
        assert "dsposer_embedding_total" in res["skipped_rows"]
    expected += ["dsposer_live", "regression_live"]
    assert list(res["rows"]) == expected
    for row in res["rows"].values():
        for key in ROW_KEYS:
            assert isinstance(row[key], float) and row[key] >= 0
            assert f"{key}_ci95" in row
    assert res["rows"]["vqvae_recon"]["mpjpe_cm"] < res["rows"]["head_only"]["mpjpe_cm"]
    assert set(res["by_regime"]) == {"cone90", "random35"}
    assert set(res["by_subset"]) == {"test-dataset-2", "heldout"}
    for cell in (*res["by_regime"].values(), *res["by_subset"].values()):
        assert 0.0 <= cell["hand_visible_share"] <= 1.0
        assert list(cell["rows"]) == expected
    assert res["windows"] == 3 and res["by_subset"]["heldout"]["windows"] == 3
