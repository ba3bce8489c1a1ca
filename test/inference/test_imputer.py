"""HandTrajectoryImputer: loading errors, input checks, short windows, world-frame behaviour."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers.world_motion import move_world, rz

from dsposer_ros.errors import DsposerError, ModelError
from dsposer_ros.inference.hand_window import (
    canonical_frame,
    decanonicalise_hands,
    prepare_model_inputs,
    restore_outputs,
)
from dsposer_ros.inference.imputer import HandTrajectoryImputer

Windows = tuple[np.ndarray, np.ndarray, np.ndarray]




def test_missing_and_mismatched_files(tiny_model_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"missing hand_imputer\.onnx"):
        HandTrajectoryImputer.from_directory(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(tiny_model_dir, bad)
    (bad / "hand_imputer.json").write_text("{not json")
    with pytest.raises(ModelError, match="cannot read metadata"):
        HandTrajectoryImputer.from_directory(bad)
    meta = json.loads((tiny_model_dir / "hand_imputer.json").read_text())
    meta["onnx_sha256"] = "0" * 64
    (bad / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="sha256"):
        HandTrajectoryImputer.from_directory(bad)
    meta = json.loads((tiny_model_dir / "hand_imputer.json").read_text())
    meta["window"] = 40  # graph was exported for 12 frames
    (bad / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="input head"):
        HandTrajectoryImputer.from_directory(bad)
    meta["window"], meta["ensemble_size"] = 12, 5
    (bad / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match=r"members|outputs"):
        HandTrajectoryImputer.from_directory(bad)
    del meta["normalisation"]
    (bad / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(DsposerError):
        HandTrajectoryImputer.from_directory(bad)


def test_input_errors(tiny_model_dir: Path, windows: Windows) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = windows[0][0], windows[1][0], windows[2][0]
    with pytest.raises(ModelError, match="head must be"):
        imp.impute(head[:, :17], hands, vis)
    with pytest.raises(ModelError, match="hands must be"):
        imp.impute(head, hands[..., :3], vis)
    with pytest.raises(ModelError, match="visible must be"):
        imp.impute(head, hands, vis[:, :1])
    with pytest.raises(ModelError, match="bool"):
        imp.impute(head, hands, vis.astype(np.float32))
    with pytest.raises(ModelError, match="frames"):
        imp.impute(np.concatenate([head, head]), np.concatenate([hands, hands]),
                   np.concatenate([vis, vis]))
    bad = head.copy()
    bad[3, 14] = np.nan
    with pytest.raises(ModelError, match="NaN"):
        imp.impute(bad, hands, vis)
    vis1 = vis.copy()
    vis1[2, 0] = True
    bad_hands = hands.copy()
    bad_hands[2, 0, 1] = np.nan
    with pytest.raises(ModelError, match="visible hand contains NaN"):
        imp.impute(head, bad_hands, vis1)
    with pytest.raises(ValueError):  # InputError is also a ValueError
        imp.impute(head[None], hands[None], vis[None])


def test_invisible_values_are_ignored_and_nan_is_fine_there(tiny_model_dir: Path,
                                                            windows: Windows) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = (x[1] for x in windows)
    ref = imp.impute(head, hands, vis)
    junk = hands.copy()
    junk[~vis] = np.nan
    out = imp.impute(head, junk, vis)
    np.testing.assert_array_equal(out.mean, ref.mean)
    np.testing.assert_array_equal(out.observed, vis)
    assert out.mean.shape == out.aleatoric.shape == out.epistemic.shape == (12, 2, 9)
    assert (out.aleatoric > 0).all() and (out.epistemic >= 0).all()
    np.testing.assert_allclose(out.total, out.aleatoric + out.epistemic)


@pytest.mark.parametrize("t", [1, 5, 11, 12])
def test_short_windows_equal_padded_run(tiny_model_dir: Path, windows: Windows, t: int) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = (x[2][-t:] for x in windows)
    out = imp.impute(head, hands, vis)
    assert out.mean.shape == (t, 2, 9) and out.observed.shape == (t, 2)
    pad = 12 - t
    head_p = np.concatenate([np.repeat(head[:1], pad, 0), head])
    hands_p = np.concatenate([np.repeat(hands[:1], pad, 0), hands])
    vis_p = np.concatenate([np.zeros((pad, 2), bool), vis])
    full = imp.impute(head_p, hands_p, vis_p)
    np.testing.assert_allclose(out.mean, full.mean[pad:], atol=1e-9)


def test_batch_matches_single_and_d3_model(tiny_model_dir: Path, tiny_model_dir_d3: Path,
                                           windows: Windows) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = windows
    batch = imp.impute_batch(head, hands, vis)
    one = imp.impute(head[3], hands[3], vis[3])
    np.testing.assert_allclose(batch.mean[3], one.mean, atol=1e-6)
    np.testing.assert_allclose(batch.epistemic[3], one.epistemic, atol=1e-9)
    imp3 = HandTrajectoryImputer.from_directory(tiny_model_dir_d3)
    assert imp3.dimension_names == ("x", "y", "z")
    out3 = imp3.impute(head[0], hands[0, ..., :3], vis[0])
    assert out3.mean.shape == (12, 2, 3)


def test_world_outputs_follow_the_wearer(tiny_model_dir: Path, windows: Windows) -> None:
    """Rotating and shifting the world moves the imputed means with it; z variances stay."""
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = (x[4] for x in windows)
    a, shift = -1.3, np.array([2.0, 5.0, 0.0])
    h2, g2 = move_world(head, hands, a, shift)
    o1, o2 = imp.impute(head, hands, vis), imp.impute(h2, g2, vis)
    np.testing.assert_allclose(o2.mean[..., :3], o1.mean[..., :3] @ rz(a).T + shift, atol=1e-5)
    np.testing.assert_allclose(o2.aleatoric[..., 2], o1.aleatoric[..., 2], rtol=1e-4)
    np.testing.assert_allclose(o2.epistemic[..., 2], o1.epistemic[..., 2], rtol=1e-3,
                               atol=1e-12)
    # trace of each 3x3 block is rotation invariant
    np.testing.assert_allclose(o2.aleatoric[..., :3].sum(-1), o1.aleatoric[..., :3].sum(-1),
                               rtol=1e-4)


def test_restore_outputs_decomposition_in_world_frame(windows: Windows) -> None:
    from dsposer_ros.inference.hand_window import Normalisation

    head, hands, vis = windows
    norm = Normalisation(np.zeros(18), np.ones(18), np.zeros(9), np.full(9, 2.0))
    _, _, frame = prepare_model_inputs(head, hands, vis, norm, imp_canon())
    rng = np.random.default_rng(1)
    mm = rng.normal(size=(4, *hands.shape))
    mv = rng.uniform(0.1, 1.0, size=(4, *hands.shape))
    mean, ale, epi = restore_outputs(mm, mv, norm, frame)
    world = decanonicalise_hands(mm * 2.0, frame)  # each member's mean in the world frame
    np.testing.assert_allclose(mean, world.mean(0), atol=1e-12)
    np.testing.assert_allclose(epi, world.var(0), atol=1e-12)
    np.testing.assert_allclose(ale[..., 2], 4.0 * mv[..., 2].mean(0), atol=1e-12)


def imp_canon():
    from dsposer_ros.inference.hand_window import CanonicalisationConfig

    return CanonicalisationConfig()


def test_canonical_frame_is_from_the_newest_frame(windows: Windows) -> None:
    head = windows[0]
    f = canonical_frame(head)
    np.testing.assert_allclose(f.origin_m[:, :2], head[:, -1, 12:14])


def test_head_pose_instead_of_features(tiny_model_dir: Path, windows: Windows) -> None:
    from dsposer_ros.geometry import matrix_to_quat, rot6d_to_matrix
    from dsposer_ros.signals.tracking import head_signal_from_poses

    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    head, hands, vis = (x[5] for x in windows)
    pose = np.concatenate([head[:, 12:15], matrix_to_quat(rot6d_to_matrix(head[:, :6]))], -1)
    by_pose = imp.impute(None, hands, vis, head_pose=pose)
    by_features = imp.impute(head_signal_from_poses(pose[:, :3], pose[:, 3:]), hands, vis)
    np.testing.assert_allclose(by_pose.mean, by_features.mean, atol=1e-9)
    with pytest.raises(ModelError, match="exactly one"):
        imp.impute(head, hands, vis, head_pose=pose)
    with pytest.raises(ModelError, match="head_pose must be"):
        imp.impute(None, hands, vis, head_pose=pose[:, :6])


def test_variance_scale_scales_both_variances(tiny_model_dir: Path, tmp_path: Path,
                                              windows: Windows) -> None:
    scaled = tmp_path / "scaled"
    shutil.copytree(tiny_model_dir, scaled)
    meta = json.loads((scaled / "hand_imputer.json").read_text())
    meta["variance_scale"] = 2.5
    (scaled / "hand_imputer.json").write_text(json.dumps(meta))
    head, hands, vis = (x[6] for x in windows)
    ref = HandTrajectoryImputer.from_directory(tiny_model_dir).impute(head, hands, vis)
    out = HandTrajectoryImputer.from_directory(scaled).impute(head, hands, vis)
    np.testing.assert_allclose(out.mean, ref.mean)
    np.testing.assert_allclose(out.aleatoric, 2.5 * ref.aleatoric, rtol=1e-12)
    np.testing.assert_allclose(out.epistemic, 2.5 * ref.epistemic, rtol=1e-12)


def test_published_mean_is_the_observation_on_observed_frames(tiny_model_dir: Path,
                                                              windows: Windows) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_model_dir)
    assert imp.format_version == 2
    head, hands, vis = windows
    out = imp.impute_batch(head, hands, vis)
    np.testing.assert_allclose(out.mean[vis], hands[vis], atol=1e-5)
    assert (out.epistemic[vis] < 1e-10).all()  # every member publishes the observation
    np.testing.assert_allclose(out.aleatoric[vis][:, 2], 1e-3 * imp.norm.hand_std[2] ** 2,
                               rtol=1e-4)  # z: no rotation mixes it


def test_reads_the_paper_mae_format_too(tiny_mae_model_dir: Path, windows: Windows) -> None:
    imp = HandTrajectoryImputer.from_directory(tiny_mae_model_dir)
    assert imp.format_version == 1 and imp.prior_offsets is None
    head, hands, vis = windows
    out = imp.impute_batch(head, hands, vis)
    assert np.isfinite(out.mean).all()


def test_an_unknown_prior_kind_is_a_clear_error(tiny_model_dir: Path, tmp_path: Path) -> None:
    model = shutil.copytree(tiny_model_dir, tmp_path / "m")
    meta = json.loads((model / "hand_imputer.json").read_text())
    assert HandTrajectoryImputer.from_directory(model).prior_kind == "world"  # absent: world
    meta["prior_kind"] = "spline"
    (model / "hand_imputer.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="prior_kind"):
        HandTrajectoryImputer.from_directory(model)
