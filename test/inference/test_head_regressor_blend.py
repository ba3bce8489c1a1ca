"""The head-regressor blend: its table, known-answer weights, the fit, and the imputer's use."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.errors import ModelError
from dsposer_ros.evaluation.bench_imputer import synthetic_window
from dsposer_ros.evaluation.head_blend_fit import balanced_weights, fit_blend_weights
from dsposer_ros.inference.head_regressor_blend import (
    RHO_EDGES,
    HeadRegressorBlend,
    disagreement_ratio,
    optimal_weights,
)
from dsposer_ros.inference.imputer import HandTrajectoryImputer

N_BINS = len(RHO_EDGES) + 1
MODELS = Path(__file__).resolve().parents[2] / "models"


def _blend(w: float | list[float]) -> HeadRegressorBlend:
    return HeadRegressorBlend(np.broadcast_to(np.asarray(w, float), (N_BINS,)).copy(), 1e-3)


def test_table_is_checked_and_round_trips() -> None:
    with pytest.raises(ValueError, match="weights"):
        HeadRegressorBlend(np.full(3, 0.5), 1.0)
    with pytest.raises(ValueError, match="weights"):
        HeadRegressorBlend(np.full(N_BINS, 1.5), 1.0)
    with pytest.raises(ValueError, match="expected"):
        HeadRegressorBlend(np.full(N_BINS, 0.5), 0.0)
    b = HeadRegressorBlend(np.random.default_rng(0).uniform(size=N_BINS), 2e-3)
    again = HeadRegressorBlend.from_dict(json.loads(json.dumps(b.to_dict())))
    np.testing.assert_allclose(again.weights, b.weights, atol=1e-4)
    assert again.expected_disagreement_m2 == pytest.approx(2e-3)


def test_only_hands_unseen_in_the_window_move() -> None:
    rng = np.random.default_rng(1)
    mean, regressed = rng.normal(size=(3, 40, 2, 9)), rng.normal(size=(3, 40, 2, 3))
    vis = np.zeros((3, 40, 2), bool)
    vis[0, 5, 0] = vis[1, :, 1] = True  # window 0: left seen once; window 1: right always
    full = _blend(1.0).apply(mean, regressed, vis)
    unseen = np.ones((3, 2), bool)
    unseen[0, 0] = unseen[1, 1] = False
    for n, h in zip(*np.nonzero(~unseen), strict=True):  # seen somewhere: untouched
        np.testing.assert_array_equal(full[n, :, h], mean[n, :, h])
    for n, h in zip(*np.nonzero(unseen), strict=True):
        np.testing.assert_allclose(full[n, :, h, :3], regressed[n, :, h])
    np.testing.assert_array_equal(full[..., 3:], mean[..., 3:])  # rotations are the imputer's
    half = _blend(0.5).apply(mean, regressed, vis)
    np.testing.assert_allclose(half[2, :, :, :3], (mean[2, :, :, :3] + regressed[2]) / 2)
    np.testing.assert_array_equal(_blend(0.0).apply(mean, regressed, vis), mean)


def test_weight_follows_the_disagreement_bin() -> None:
    mean = np.zeros((2, 40, 2, 3))
    regressed = np.zeros((2, 40, 2, 3))
    regressed[1, ..., 0] = 1.0  # 1 m^2 per frame of disagreement: rho 1000 at expected 1e-3
    vis = np.zeros((2, 40, 2), bool)
    assert disagreement_ratio(mean, regressed, 1e-3)[1, 0, 0] == pytest.approx(1000.0)
    b = _blend([0.6] * (N_BINS - 1) + [0.0])  # no weight where they disagree most
    w = b.regressor_weight(mean, regressed, vis)
    assert (w[0] == 0.6).all() and (w[1] == 0.0).all()


def test_optimal_weights_known_answers() -> None:
    # independent errors of variance 1 and 3: w = 1 / (1 + 3); identical errors: no weight
    w = optimal_weights(np.array([100.0, 5.0]), np.array([300.0, 5.0]), np.array([0.0, 5.0]))
    np.testing.assert_allclose(w, [0.25, 0.0])
    # the second estimate strictly worse and perfectly correlated: never above 0
    assert optimal_weights(np.array([1.0]), np.array([4.0]), np.array([2.0]))[0] == 0.0


def test_fit_recovers_the_weight_of_independent_errors() -> None:
    """Imputer error sd 2 cm, regressor 4 cm, independent: the weight on the regressor is
    4 / (4 + 16) = 0.2, and the expected disagreement is 3 * (4 + 16) cm^2 per frame."""
    rng = np.random.default_rng(2)
    n, t = 2000, 40
    truth = rng.normal(size=(n, t, 2, 3))
    mean = np.concatenate([truth + rng.normal(0, 0.02, truth.shape), np.zeros((n, t, 2, 6))], -1)
    regressed = truth + rng.normal(0, 0.04, truth.shape)
    vis = np.zeros((n, t, 2), bool)
    vis[: n // 2, 3] = True  # half the windows see both hands once: not used by the fit
    blend = fit_blend_weights([(vis, mean)], regressed, truth, np.ones(n, bool))
    assert blend.expected_disagreement_m2 == pytest.approx(3 * 0.002, rel=0.05)
    w = blend.regressor_weight(mean, regressed, vis)
    assert (w[: n // 2] == 0).all()
    assert abs(np.median(w[n // 2:]) - 0.2) < 0.03


def test_balanced_weights_give_each_dataset_the_same_total() -> None:
    labels = np.array(["dataset-1"] * 10 + ["dataset-2"] * 90)
    w = balanced_weights(labels)
    assert w[:10].sum() == pytest.approx(w[10:].sum()) and w.mean() == pytest.approx(1.0)


@pytest.fixture(scope="module")
def committed() -> HandTrajectoryImputer:
    if not (MODELS / "hand_imputer" / "hand_imputer.onnx").exists():
        pytest.skip("models/hand_imputer not present")
    if '"head_regressor_blend": {' not in (MODELS / "hand_imputer" / "hand_imputer.json"
                                           ).read_text():
        pytest.skip("the committed imputer has no head-regressor blend")
    return HandTrajectoryImputer.from_directory(MODELS / "hand_imputer", head_blend=True)


def test_the_blend_is_opt_in(committed: HandTrajectoryImputer, tiny_model_dir: Path) -> None:
    default = HandTrajectoryImputer.from_directory(MODELS / "hand_imputer")
    assert default.head_blend is None and default.head_regressor is None
    # with it, the variance scale fitted for it (the evaluation's --head-blend --write-scale)
    spec = json.loads((MODELS / "hand_imputer" / "hand_imputer.json").read_text())
    assert committed.variance_scale == spec["head_regressor_blend"]["variance_scale"]
    assert default.variance_scale == spec["variance_scale"]
    with pytest.raises(ModelError, match="no head_regressor_blend"):
        HandTrajectoryImputer.from_directory(tiny_model_dir, head_blend=True)


def test_committed_imputer_blends_only_unseen_frames(committed: HandTrajectoryImputer) -> None:
    head, hands, vis = synthetic_window(committed)
    vis = vis.copy()
    vis[:, 1] = False  # the right hand never seen: the regressor gets a say there
    with_blend = committed.impute(head, hands, vis)
    without = committed.impute(head, hands, vis, head_blend=False)
    np.testing.assert_array_equal(with_blend.mean[vis], without.mean[vis])
    assert np.abs(with_blend.mean[:, 1, :3] - without.mean[:, 1, :3]).max() > 1e-4
    np.testing.assert_array_equal(with_blend.total, without.total)  # variances unchanged


def test_missing_regressor_is_a_clear_model_error(committed: HandTrajectoryImputer,
                                                  tmp_path: Path) -> None:
    copy = tmp_path / "models" / "hand_imputer"
    shutil.copytree(MODELS / "hand_imputer", copy)
    name = json.loads((copy / "hand_imputer.json").read_text())["head_regressor_blend"][
        "regressor"].removeprefix("../")
    assert HandTrajectoryImputer.from_directory(copy).head_blend is None  # off: not needed
    with pytest.raises(ModelError, match=f"needs the regressor at '\\.\\./{name}'"):
        HandTrajectoryImputer.from_directory(copy, head_blend=True)
    shutil.copytree(MODELS / name, tmp_path / "models" / name)
    assert HandTrajectoryImputer.from_directory(copy, head_blend=True).head_blend is not None


def test_fit_command_writes_a_blend_the_imputer_loads(committed: HandTrajectoryImputer,
                                                      tmp_path: Path, capsys) -> None:
    from dsposer_ros.evaluation.head_blend_fit import main

    models = tmp_path / "models"
    for name in ("hand_imputer", "hand_head_regressor_augmented"):
        shutil.copytree(MODELS / name, models / name)
    meta_path = models / "hand_imputer" / "hand_imputer.json"
    meta = json.loads(meta_path.read_text())
    meta.pop("head_regressor_blend")
    meta_path.write_text(json.dumps(meta))
    main(["--model", str(models / "hand_imputer"), "--regressor",
          str(models / "hand_head_regressor_augmented"), "--data", "synthetic",
          "--synthetic-n", "48",
          "--write"])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    written = json.loads(meta_path.read_text())
    assert written["head_regressor_blend_fit"]["kept"] == report["kept"]
    if report["kept"]:
        assert report["blend_cm"] < report["alone_cm"]
        assert written["head_regressor_blend"]["regressor"] == "../hand_head_regressor_augmented"
        imp = HandTrajectoryImputer.from_directory(models / "hand_imputer", head_blend=True)
        assert imp.head_blend is not None
    else:
        assert written["head_regressor_blend"] is None


def test_a_bad_blend_in_the_metadata_is_a_model_error(committed: HandTrajectoryImputer,
                                                      tmp_path: Path) -> None:
    copy = tmp_path / "hand_imputer"
    shutil.copytree(MODELS / "hand_imputer", copy)
    meta = json.loads((copy / "hand_imputer.json").read_text())
    for bad in ({**meta["head_regressor_blend"], "weights": [0.5, 0.5]},
                {**meta["head_regressor_blend"], "variance_scale": "big"}, [1, 2]):
        (copy / "hand_imputer.json").write_text(json.dumps({**meta, "head_regressor_blend": bad}))
        with pytest.raises(ModelError, match="bad head_regressor_blend"):
            HandTrajectoryImputer.from_directory(copy, head_blend=True)
