"""The imputer's interpolation blend: gap geometry, weights, table fitting, its use."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.hand_prior import hand_prior
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.inference.interpolation_blend import (
    MAX_NEAREST,
    MAX_SPAN,
    InterpolationBlend,
    edge_speed_bucket,
    fit_interpolation_variance,
    fit_speed_tables,
    gap_geometry,
)

SHAPE = (MAX_NEAREST + 1, MAX_SPAN + 1)


def test_gap_geometry_known_answers() -> None:
    vis = np.zeros((7, 2), bool)
    vis[[0, 3], 0] = True  # hand 0: seen at 0 and 3, then one-sided to the end
    nearest, span, anchored = gap_geometry(vis)
    assert nearest[:, 0].tolist() == [0, 1, 1, 0, 1, 2, 3]
    assert span[:, 0].tolist() == [0, 3, 3, 0, 0, 0, 0]
    assert anchored[:, 0].all() and not anchored[:, 1].any()


def test_weights_follow_the_variances_and_leave_observed_and_unseen_hands_alone() -> None:
    vis = np.zeros((5, 2), bool)
    vis[0, 0] = vis[4, 0] = True
    blend = InterpolationBlend(np.full(SHAPE, 1e-2), strength=1.0)
    var = np.full((5, 2, 3), 1e-2)
    w = blend.model_weight(vis, var)
    np.testing.assert_allclose(w[1:4, 0], 0.5)  # equal variances: halfway
    assert (w[[0, 4], 0] == 1).all() and (w[:, 1] == 1).all()
    assert (blend.model_weight(vis, var * 1e-6)[1:4, 0] > 0.999).all()  # a sure model
    assert (blend.model_weight(vis, var * 1e6)[1:4, 0] < 1e-3).all()  # an unsure one
    mean, interp = np.zeros((5, 2, 9)), np.ones((5, 2, 9))
    out = blend.apply(mean, interp, vis, var)
    np.testing.assert_allclose(out[2, 0], 0.5)  # every dimension, 6D too
    np.testing.assert_allclose(out[:, 1], 0.0)
    np.testing.assert_allclose(out[[0, 4], 0], 0.0)


def test_fitted_table_known_answers_and_no_holes() -> None:
    nearest = np.array([1] * 30 + [1] * 5 + [3] * 25)
    span = np.array([2] * 30 + [9] * 5 + [0] * 25)
    sq = np.array([1.0] * 30 + [7.0] * 5 + [4.0] * 25)
    t = fit_interpolation_variance(nearest, span, sq, min_count=20)
    assert t.shape == SHAPE and np.isfinite(t).all()
    assert t[1, 2] == pytest.approx(1.0)
    assert t[1, 9] == pytest.approx((30 + 35) / 35)  # sparse: the row's mean
    assert t[3, 0] == pytest.approx(4.0)
    np.testing.assert_allclose(t[2], t[1])  # an empty row takes the one before
    np.testing.assert_allclose(t[0], t[1])  # row 0 the first filled one
    np.testing.assert_allclose(t[MAX_NEAREST], t[3])
    with pytest.raises(ValueError, match="no samples"):
        fit_interpolation_variance(nearest[:0], span[:0], sq[:0])


def test_edge_speed_bucket_known_answers() -> None:
    vis = np.zeros((8, 2), bool)
    vis[[0, 1, 5], 0] = True  # seen at 0-1 (3 cm apart), alone at 5
    vis[[3], 1] = True  # right hand: one lone sighting, no speed anywhere
    hands = np.full((8, 2, 3), np.nan)
    hands[0, 0], hands[1, 0], hands[5, 0] = [0, 0, 0], [0.03, 0, 0], [1.0, 0, 0]
    hands[3, 1] = [0, 0, 0]
    b = edge_speed_bucket(hands, vis, (0.01, 0.02, 0.04))
    # frames 2-4 lie between the moving pair (3 cm/frame: bucket 2) and the lone sighting;
    # the lone sighting itself and frames 6-7 after it have no speed: unknown (bucket 4)
    assert b[:, 0].tolist() == [2, 2, 2, 2, 2, 4, 4, 4]
    assert (b[:, 1] == 4).all()
    tables = np.stack([np.full(SHAPE, v) for v in (1.0, 2.0, 3.0, 4.0, 5.0)])
    blend = InterpolationBlend(tables, 1.0, (0.01, 0.02, 0.04))
    var = np.full((8, 2, 3), 3.0)
    w = blend.model_weight(vis, var, hands)
    np.testing.assert_allclose(w[2:5, 0], 0.5)  # bucket 2's variance 3 against the model's 3
    np.testing.assert_allclose(w[6:, 0], 5 / 8)  # unknown speed: bucket 4
    with pytest.raises(ValueError, match="pass the hands"):
        blend.model_weight(vis, var)
    with pytest.raises(ValueError, match="shape"):
        InterpolationBlend(tables[:3], 1.0, (0.01, 0.02, 0.04))


def test_speed_tables_fall_back_to_all_samples_where_a_bucket_is_thin() -> None:
    n = 1000
    nearest, span = np.ones(n, int), np.full(n, 2)
    bucket = np.r_[np.zeros(900, int), np.ones(100, int)]
    sq = np.r_[np.full(900, 1.0), np.full(100, 11.0)]
    t = fit_speed_tables(nearest, span, bucket, sq, n_buckets=3, min_bucket=500)
    assert t.shape == (3, *SHAPE)
    assert t[0, 1, 2] == pytest.approx(1.0)
    assert t[1, 1, 2] == pytest.approx(2.0) and t[2, 1, 2] == pytest.approx(2.0)  # pooled


def _with_blend(src: Path, dst: Path, blend: dict | None) -> Path:
    shutil.copytree(src, dst)
    meta = json.loads((dst / "hand_imputer.json").read_text())
    meta["interpolation_blend"] = blend
    (dst / "hand_imputer.json").write_text(json.dumps(meta))
    return dst


def test_model_blends_only_invisible_frames_of_seen_hands(tiny_model_dir: Path, tmp_path: Path,
                                                          windows) -> None:
    head, hands, vis = windows
    vis = vis.copy()
    vis[:, :, 1] = False  # the right hand is never seen: no interpolation to blend with
    table = np.full(SHAPE, 1e-3).tolist()
    plain = HandTrajectoryImputer.from_directory(tiny_model_dir)
    ref = plain.impute_batch(head, hands, vis)
    weak = HandTrajectoryImputer.from_directory(
        _with_blend(tiny_model_dir, tmp_path / "weak", {"variance_m2": table, "strength": 1e-9}))
    strong = HandTrajectoryImputer.from_directory(
        _with_blend(tiny_model_dir, tmp_path / "strong", {"variance_m2": table, "strength": 1e9}))
    prior = hand_prior(head, hands, vis, plain.prior_offsets, plain.canon.forward_axis)
    out = weak.impute_batch(head, hands, vis)
    blended = vis.any(1)[:, None, :] & ~vis
    assert blended[..., 0].any()
    np.testing.assert_allclose(out.mean[blended], prior[blended], atol=1e-6)
    np.testing.assert_allclose(out.mean[~blended], ref.mean[~blended])
    np.testing.assert_allclose(out.aleatoric, ref.aleatoric)  # the variances stay the model's
    np.testing.assert_allclose(weak.impute_batch(head, hands, vis, blend=False).mean, ref.mean)
    np.testing.assert_allclose(strong.impute_batch(head, hands, vis).mean, ref.mean, atol=1e-6)
    assert np.abs(out.mean[blended] - ref.mean[blended]).max() > 1e-3  # the residual is not 0


def test_bad_blend_metadata_is_a_clear_error(tiny_model_dir: Path, tiny_mae_model_dir: Path,
                                             tmp_path: Path) -> None:
    bad = _with_blend(tiny_model_dir, tmp_path / "bad", {"variance_m2": [[1.0]], "strength": 1})
    with pytest.raises(ModelError, match="bad interpolation_blend"):
        HandTrajectoryImputer.from_directory(bad)
    mae = _with_blend(tiny_mae_model_dir, tmp_path / "mae",
                      {"variance_m2": np.ones(SHAPE).tolist(), "strength": 1.0})
    with pytest.raises(ModelError, match="needs format 2"):
        HandTrajectoryImputer.from_directory(mae)


def test_fit_cli_stores_a_blend_that_reproduces_its_validation_figure(tiny_model_dir: Path,
                                                                      tmp_path: Path) -> None:
    from dsposer_ros.evaluation.blend_fit import main
    from dsposer_ros.evaluation.generalisation import regime_visibility, run_imputer
    from dsposer_ros.evaluation.imputation import load_subset
    from dsposer_ros.evaluation.metrics import position_error_cm

    model = shutil.copytree(tiny_model_dir, tmp_path / "model")
    main(["--model", str(model), "--data", "synthetic", "--synthetic-n", "48",
          "--regimes", "cone90", "random35", "random70", "--write"])
    meta = json.loads((model / "hand_imputer.json").read_text())
    fit = meta["interpolation_blend_fit"]
    assert len(fit["grid"]) > 5 and fit["chosen_cm"] <= fit["without_blend_cm"]
    # an untrained model's residual is noise: interpolation should win a share of the weight
    assert fit["chosen_strength"] is not None and meta["interpolation_blend"] is not None
    imp = HandTrajectoryImputer.from_directory(model)
    args = type("A", (), {"data": "synthetic", "synthetic_n": 48, "stride": 20,
                          "cache_dir": None, "max_windows": 0})()
    val = load_subset("val", imp, args)
    total, count = 0.0, 0
    for r in ("cone90", "random35", "random70"):
        vis = regime_visibility(r, val, seed=1)
        e = position_error_cm(run_imputer(imp, val.head, val.hands, vis).mean[..., :3],
                              val.hands[..., :3])[~vis]
        total, count = total + e.sum(), count + e.size
    assert total / count == pytest.approx(fit["chosen_cm"], rel=1e-6)


def test_the_blend_can_weigh_the_model_against_head_relative_interpolation(
        tiny_model_dir: Path, tmp_path: Path, windows) -> None:
    from dsposer_ros.inference.hand_prior import head_relative_interpolation

    head, hands, vis = windows
    table = np.full(SHAPE, 1e-3).tolist()
    spec = {"variance_m2": table, "strength": 1e-9, "interpolant": "head_relative"}
    imp = HandTrajectoryImputer.from_directory(_with_blend(tiny_model_dir, tmp_path / "m", spec))
    assert imp.blend.interpolant == "head_relative"
    assert InterpolationBlend.from_dict(imp.blend.to_dict()).interpolant == "head_relative"
    out = imp.impute_batch(head, hands, vis)
    interp = head_relative_interpolation(head, hands, vis, imp.prior_offsets,
                                         imp.canon.forward_axis)
    world = hand_prior(head, hands, vis, imp.prior_offsets, imp.canon.forward_axis)
    blended = vis.any(1)[:, None, :] & ~vis
    np.testing.assert_allclose(out.mean[blended], interp[blended], atol=1e-6)
    assert np.abs(interp[blended] - world[blended]).max() > 1e-3  # not the world prior
    np.testing.assert_allclose(out.mean[vis], hands[vis], atol=1e-6)  # observed: kept
    with pytest.raises(ValueError, match="interpolant"):
        InterpolationBlend(np.ones(SHAPE), 1.0, interpolant="cubic")
