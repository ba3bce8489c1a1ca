"""The imputer's observation check: hidden runs, variance factors, and their use in the blend."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.inference.imputer_check import check_scales, check_windows
from dsposer_ros.inference.interpolation_blend import MAX_NEAREST, MAX_SPAN, InterpolationBlend
from dsposer_ros.inference.observation_check import (
    check_visibility,
    run_index,
    run_ratios,
    variance_scales,
)

SHAPE = (MAX_NEAREST + 1, MAX_SPAN + 1)


def test_runs_are_numbered_and_every_second_one_is_hidden() -> None:
    vis = np.zeros((10, 2), bool)
    vis[[1, 2, 5, 8, 9], 0] = True  # three runs: 1-2, 5, 8-9
    vis[4, 1] = True  # one run only: nothing to hide
    assert run_index(vis)[:, 0].tolist() == [0, 1, 1, 0, 0, 2, 0, 0, 3, 3]
    shown, hidden = check_visibility(vis)
    assert np.flatnonzero(hidden[:, 0]).tolist() == [5]
    assert np.flatnonzero(shown[:, 0]).tolist() == [1, 2, 8, 9]
    assert not hidden[:, 1].any() and shown[4, 1]
    # the other parity: the odd-numbered runs, of hands seen more than once
    shown, hidden = check_visibility(vis, parity=1)
    assert np.flatnonzero(hidden[:, 0]).tolist() == [1, 2, 8, 9]
    assert np.flatnonzero(shown[:, 0]).tolist() == [5]
    assert not hidden[:, 1].any() and shown[4, 1]
    with pytest.raises(ValueError, match="parity"):
        check_visibility(vis, parity=2)


def _case(model_err: float, interp_err: float):
    """One window, hand 0 seen in runs 1 (frames 0-1), 2 (frames 4-5), 3 (frame 9); the check
    hides run 2. Both methods predict a variance of 1e-4 m^2 per coordinate there."""
    vis = np.zeros((1, 10, 2), bool)
    vis[0, [0, 1, 4, 5, 9], 0] = True
    shown, hidden = check_visibility(vis)
    hands = np.zeros((1, 10, 2, 3))
    model = hands.copy()
    model[..., 0] = model_err  # an error on one of three coordinates
    interp = hands.copy()
    interp[..., 0] = interp_err
    var = np.full((1, 10, 2), 1e-4)
    anchored = shown.any(-2, keepdims=True) & np.ones_like(shown)
    return hands, hidden, run_index(vis), anchored, model, var, interp, var


def test_scales_are_each_methods_error_over_its_variance_shrunk_to_one() -> None:
    # model: squared error 3e-4 / 3 coordinates = 1e-4 = its variance: ratio 1
    # interpolation: error 3x larger: squared 9x: ratio 9; one hidden run, one pseudo-run
    ratio_m, ratio_i, has = run_ratios(*_case(np.sqrt(3e-4), 3 * np.sqrt(3e-4)))
    assert has.shape == (1, 1, 2) and has[0, 0].tolist() == [True, False]
    assert ratio_m[0, 0, 0] == pytest.approx(1.0) and ratio_i[0, 0, 0] == pytest.approx(9.0)
    model_scale, interp_scale = variance_scales(ratio_m, ratio_i, has, 1.0)
    assert model_scale[0, 0] == pytest.approx(1.0)
    assert interp_scale[0, 0] == pytest.approx((1 + 9) / 2)
    assert model_scale[0, 1] == 1.0 and interp_scale[0, 1] == 1.0  # hand 1: nothing hidden
    # expected ratios: what validation windows give; a window like them is left as fitted
    model_scale, interp_scale = variance_scales(ratio_m, ratio_i, has, 1.0, expected=(1.0, 9.0))
    assert model_scale[0, 0] == pytest.approx(1.0) and interp_scale[0, 0] == pytest.approx(1.0)
    model_scale, _ = variance_scales(ratio_m, ratio_i, has, 3.0)
    assert model_scale[0, 0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="prior_runs"):
        variance_scales(ratio_m, ratio_i, has, 0.0)
    with pytest.raises(ValueError, match="expected"):
        variance_scales(ratio_m, ratio_i, has, 1.0, expected=(0.0, 1.0))


def test_a_hidden_run_with_nothing_left_to_anchor_it_is_not_counted() -> None:
    hands, hidden, runs, anchored, model, var, interp, _ = _case(1.0, 1.0)
    ratio_m, ratio_i, has = run_ratios(hands, hidden, runs, np.zeros_like(anchored),
                                       model, var, interp, var)
    assert not has.any()
    model_scale, interp_scale = variance_scales(ratio_m, ratio_i, has, 1.0)
    assert (model_scale == 1).all() and (interp_scale == 1).all()


def test_scales_move_the_weight_towards_the_method_that_did_better() -> None:
    vis = np.zeros((1, 6, 2), bool)
    vis[0, [0, 5], 0] = True
    blend = InterpolationBlend(np.full(SHAPE, 1e-2), strength=1.0, check_prior_runs=1.0)
    var = np.full((1, 6, 2, 3), 1e-2)
    even = blend.model_weight(vis, var)
    np.testing.assert_allclose(even[0, 1:5, 0], 0.5)
    ones = np.ones((1, 2))
    worse_model = blend.model_weight(vis, var, scales=(ones * 4, ones))
    np.testing.assert_allclose(worse_model[0, 1:5, 0], 1 / 5)
    worse_interp = blend.model_weight(vis, var, scales=(ones, ones * 4))
    np.testing.assert_allclose(worse_interp[0, 1:5, 0], 4 / 5)
    assert (worse_model[0, [0, 5], 0] == 1).all() and (worse_model[0, :, 1] == 1).all()
    assert InterpolationBlend.from_dict(blend.to_dict()).check_prior_runs == 1.0
    other = {**blend.to_dict(), "check_expected_ratio": [0.5, 0.25]}
    assert InterpolationBlend.from_dict(other).check_expected_ratio == (0.5, 0.25)
    assert InterpolationBlend.from_dict({"variance_m2": np.ones(SHAPE).tolist(),
                                         "strength": 1.0}).check_prior_runs is None
    with pytest.raises(ValueError, match="check_prior_runs"):
        InterpolationBlend(np.ones(SHAPE), 1.0, check_prior_runs=-1.0)
    with pytest.raises(ValueError, match="check_expected_ratio"):
        InterpolationBlend(np.ones(SHAPE), 1.0, check_prior_runs=1.0, check_expected_ratio=(1.0,))


def _with_check(src: Path, dst: Path, check: float | None, parities: int = 1,
                interpolation: bool = True) -> Path:
    shutil.copytree(src, dst)
    meta = json.loads((dst / "hand_imputer.json").read_text())
    meta["interpolation_blend"] = {"variance_m2": np.full(SHAPE, 1e-3).tolist(),
                                   "strength": 1.0, "check_prior_runs": check,
                                   "check_parities": parities,
                                   "check_interpolation": interpolation}
    (dst / "hand_imputer.json").write_text(json.dumps(meta))
    return dst


def test_the_model_runs_the_check_only_where_a_hand_was_seen_twice(
        tiny_model_dir: Path, tmp_path: Path, windows) -> None:
    head, hands, _ = windows
    n, t = head.shape[:2]
    vis = np.zeros((n, t, 2), bool)
    vis[:, 1:3, 0] = True  # every window: the left hand seen once
    vis[0, 8:10, 0] = True  # window 0: and again later (a second run for the check to hide)
    plain = HandTrajectoryImputer.from_directory(_with_check(tiny_model_dir, tmp_path / "a", None))
    checked = HandTrajectoryImputer.from_directory(
        _with_check(tiny_model_dir, tmp_path / "b", 1.0))
    ref = plain.impute_batch(head, hands, vis)
    out = checked.impute_batch(head, hands, vis)
    # seen once: the blend as fitted (to float32 rounding: the check's row shares the batch)
    np.testing.assert_allclose(out.mean[1:], ref.mean[1:], rtol=1e-5, atol=1e-7)
    between = ~vis[0, :, 0]
    assert np.abs(out.mean[0, between, 0] - ref.mean[0, between, 0]).max() > 1e-6
    np.testing.assert_allclose(out.mean[0, vis[0]], ref.mean[0, vis[0]])  # observed: kept
    np.testing.assert_allclose(out.aleatoric, ref.aleatoric, rtol=1e-5)  # the model's
    # one window alone gives what it gives in the batch (the check's rows do not mix)
    single = checked.impute(head[0], hands[0], vis[0])
    np.testing.assert_allclose(single.mean, out.mean[0], atol=1e-6)
    np.testing.assert_allclose(checked.impute_batch(head, hands, vis, blend=False).mean,
                               plain.impute_batch(head, hands, vis, blend=False).mean)


def test_checking_both_parities_checks_the_first_run_too(
        tiny_model_dir: Path, tmp_path: Path, windows) -> None:
    head, hands, _ = windows
    n, t = head.shape[:2]
    vis = np.zeros((n, t, 2), bool)
    vis[:, 1:3, 0] = True
    vis[:2, 8:10, 0] = True  # windows 0 and 1: seen twice
    vis[1, 4:6, 1] = True  # window 1: the right hand seen once
    one = HandTrajectoryImputer.from_directory(_with_check(tiny_model_dir, tmp_path / "a", 1.0))
    both = HandTrajectoryImputer.from_directory(
        _with_check(tiny_model_dir, tmp_path / "b", 1.0, parities=2))
    assert both.blend.check_parities == 2
    assert InterpolationBlend.from_dict(both.blend.to_dict()).check_parities == 2
    ref, out = one.impute_batch(head, hands, vis), both.impute_batch(head, hands, vis)
    np.testing.assert_allclose(out.mean[2:], ref.mean[2:], rtol=1e-5, atol=1e-7)  # seen once
    between = ~vis[0, :, 0]
    assert np.abs(out.mean[0, between, 0] - ref.mean[0, between, 0]).max() > 1e-6
    np.testing.assert_allclose(out.mean[:2][vis[:2]], ref.mean[:2][vis[:2]])  # observed: kept
    for i in (0, 1):  # each window alone as in the batch
        np.testing.assert_allclose(both.impute(head[i], hands[i], vis[i]).mean, out.mean[i],
                                   atol=1e-6)
    # twice the hidden runs for the fit: runs 1 and 2 of each window seen twice
    assert len(both.check_ratios(head, hands, vis)[0]) == 2 * len(
        one.check_ratios(head, hands, vis)[0]) == 4
    with pytest.raises(ValueError, match="check_parities"):
        InterpolationBlend(np.ones(SHAPE), 1.0, check_prior_runs=1.0, check_parities=3)


def test_fit_cli_adds_the_check_to_a_fitted_blend_and_reports_val(
        tiny_model_dir: Path, tmp_path: Path) -> None:
    from dsposer_ros.evaluation.blend_fit import main

    model = shutil.copytree(tiny_model_dir, tmp_path / "model")
    args = ["--model", str(model), "--data", "synthetic", "--synthetic-n", "32",
            "--regimes", "random35", "random70"]
    with pytest.raises(SystemExit, match="no interpolation blend"):
        main([*args, "--observation-check", "1", "--check-only"])
    main([*args, "--write"])
    fitted = json.loads((model / "hand_imputer.json").read_text())
    main([*args, "--observation-check", "2", "--check-only", "--write"])
    meta = json.loads((model / "hand_imputer.json").read_text())
    assert meta["interpolation_blend"]["check_prior_runs"] == 2.0
    assert meta["interpolation_blend"]["check_parities"] == 1
    expected = meta["interpolation_blend"]["check_expected_ratio"]
    assert report_ratio(model, expected)
    assert meta["interpolation_blend"]["strength"] == fitted["interpolation_blend"]["strength"]
    report = meta["interpolation_blend_fit"]["observation_check"]
    assert set(report["with_check_cm"]) == {"random35", "random70"}
    assert report["with_check_cm"] != report["without_check_cm"]  # random spans: runs to hide
    assert meta["interpolation_blend_fit"]["grid"] == fitted["interpolation_blend_fit"]["grid"]
    main([*args, "--observation-check", "1", "--check-parities", "2", "--check-only", "--write"])
    both = json.loads((model / "hand_imputer.json").read_text())
    assert both["interpolation_blend"]["check_parities"] == 2
    assert both["interpolation_blend_fit"]["observation_check"]["check_parities"] == 2
    assert both["interpolation_blend"]["check_expected_ratio"] != expected  # refitted
    # a blend with head-relative interpolation, then a check of the network's variance only
    main([*args, "--interpolant", "head_relative", "--write"])
    main([*args, "--observation-check", "1", "--check-model-only", "--check-only", "--write"])
    blend = json.loads((model / "hand_imputer.json").read_text())["interpolation_blend"]
    assert blend["interpolant"] == "head_relative" and blend["check_interpolation"] is False
    assert blend["check_prior_runs"] == 1.0


def test_evaluation_shows_what_the_check_adds(tiny_model_dir: Path, tmp_path: Path) -> None:
    from dsposer_ros.evaluation.imputation import main

    model = _with_check(tiny_model_dir, tmp_path / "model", 1.0)
    out = tmp_path / "eval"
    main(["--model", str(model), "--data", "synthetic", "--synthetic-n", "32", "--split", "test",
          "--out", str(out), "--subsets", "test", "--regimes", "cone90", "random50",
          "--head-regressor", str(tmp_path / "absent")])
    cells = json.loads((out / "metrics.json").read_text())["cells"]
    spans = cells[1]["invisible_cm"]
    assert spans["model"] != spans["model_without_check"]  # seen in many runs: checked
    assert "model_without_check" in cells[1]["near_observation_cm"]
    assert "| w/o check |" in (out / "metrics.md").read_text()


def report_ratio(model: Path, expected: list[float]) -> bool:
    """The stored expected ratios are the mean run ratios of the check on the fit's windows."""
    from dsposer_ros.evaluation.generalisation import regime_visibility
    from dsposer_ros.evaluation.imputation import load_subset

    imp = HandTrajectoryImputer.from_directory(model)
    args = type("A", (), {"data": "synthetic", "synthetic_n": 32, "stride": 20,
                          "cache_dir": None, "max_windows": 0})()
    val = load_subset("val", imp, args)
    parts = [imp.check_ratios(val.head, val.hands, regime_visibility(r, val, seed=1))
             for r in ("random35", "random70")]
    ratio_m = np.concatenate([p[0] for p in parts])
    ratio_i = np.concatenate([p[1] for p in parts])
    return bool(ratio_m.size and np.isclose(ratio_m.mean(), expected[0])
                and np.isclose(ratio_i.mean(), expected[1]))


def test_the_check_ignores_what_invisible_frames_hold(tiny_model_dir: Path, tmp_path: Path,
                                                      windows) -> None:
    """NaN or stale values on frames not seen change nothing, with the check running."""
    head, hands, _ = windows
    n, t = head.shape[:2]
    vis = np.zeros((n, t, 2), bool)
    vis[:, 1:3, 0] = vis[:, 7:9, 0] = True  # two runs everywhere: the check runs on every window
    imp = HandTrajectoryImputer.from_directory(_with_check(tiny_model_dir, tmp_path / "m", 1.0))
    ref = imp.impute_batch(head, hands, vis)
    junk = np.where(vis[..., None], hands, np.nan)
    with np.errstate(all="raise"):
        out = imp.impute_batch(head, junk, vis)
    np.testing.assert_array_equal(out.mean, ref.mean)


def test_the_check_can_rescale_the_model_alone(tiny_model_dir: Path, tmp_path: Path,
                                               windows) -> None:
    head, hands, _ = windows
    n, t = head.shape[:2]
    vis = np.zeros((n, t, 2), bool)
    vis[:, 1:3, 0] = vis[:, 8:10, 0] = True  # seen twice everywhere: the check runs
    both = HandTrajectoryImputer.from_directory(_with_check(tiny_model_dir, tmp_path / "a", 1.0))
    alone = HandTrajectoryImputer.from_directory(
        _with_check(tiny_model_dir, tmp_path / "b", 1.0, interpolation=False))
    assert not alone.blend.check_interpolation
    assert not InterpolationBlend.from_dict(alone.blend.to_dict()).check_interpolation
    feeds = {}
    for name, imp in (("both", both), ("alone", alone)):
        checks = check_windows(imp, head, hands, vis)
        checks = [(*c, *imp._run(c[2])) for c in checks]
        feeds[name] = check_scales(imp, head, hands, vis, checks)
    np.testing.assert_allclose(feeds["alone"][0], feeds["both"][0])  # the model's factor
    assert (feeds["alone"][1] == 1).all() and not (feeds["both"][1] == 1).all()
    out_a, out_b = alone.impute_batch(head, hands, vis), both.impute_batch(head, hands, vis)
    assert np.abs(out_a.mean - out_b.mean).max() > 1e-6
    np.testing.assert_allclose(out_a.mean[vis], out_b.mean[vis])  # observed frames: the same
