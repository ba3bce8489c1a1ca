"""Augmentations: mirroring, body size, time warp, heading, rig offsets."""

from __future__ import annotations

import numpy as np

from dsposer_ros.geometry import axis_angle_to_matrix
from dsposer_ros.inference.hand_window import CanonicalisationConfig, prepare_model_inputs
from dsposer_ros.training.augment import (
    AugmentConfig,
    Poses,
    TakeSampler,
    estimate_wrist_mirror,
    head_features,
    mirror,
    move_on_floor,
    scale_body,
    window_arrays,
)
from dsposer_ros.training.imputer_data import fit_preparation
from dsposer_ros.training.synthetic import make_takes


def random_poses(n: int = 3, t: int = 6, seed: int = 0) -> Poses:
    rng = np.random.default_rng(seed)
    return Poses(
        rng.normal(size=(n, t, 3)) + np.array([0, 0, 1.6]),
        axis_angle_to_matrix(rng.normal(size=(n, t, 3))),
        rng.normal(size=(n, t, 2, 3)) + np.array([0, 0, 1.0]),
        axis_angle_to_matrix(rng.normal(size=(n, t, 2, 3))),
    )


def test_mirroring_twice_is_the_identity_and_swaps_hands() -> None:
    p = random_poses()
    c = axis_angle_to_matrix(np.array([0.1, 2.9, -0.2]))
    once, twice = mirror(p, c), mirror(mirror(p, c), c)
    for a, b in (
        (twice.head_pos, p.head_pos),
        (twice.head_rot, p.head_rot),
        (twice.wrist_pos, p.wrist_pos),
        (twice.wrist_rot, p.wrist_rot),
    ):
        np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(once.wrist_pos[..., 1, :], p.wrist_pos[..., 0, :] * [1, -1, 1])
    assert np.allclose(np.linalg.det(once.wrist_rot), 1.0)  # still proper rotations


def test_wrist_mirror_correction_recovers_a_known_convention() -> None:
    rng = np.random.default_rng(2)
    left = axis_angle_to_matrix(np.array([0.4, -0.3, 1.0]) + rng.normal(0, 0.3, (400, 3)))
    c = axis_angle_to_matrix(np.array([0.0, 2.8, 0.3]))
    m = np.diag([1.0, -1.0, 1.0])
    right = m @ left @ m @ c  # a rig whose right wrist is the mirrored left times C
    head = np.broadcast_to(np.eye(3), (400, 3, 3))  # facing +x
    c_hat = estimate_wrist_mirror(head, np.stack([left, right], axis=1))
    np.testing.assert_allclose(c_hat, c, atol=1e-6)


def test_scaling_keeps_the_height_ratios() -> None:
    p = random_poses()
    s = np.array([0.8, 1.0, 1.2])
    q = scale_body(p, s)
    ratio = p.wrist_pos[..., 2] / p.head_pos[..., None, 2]
    np.testing.assert_allclose(q.wrist_pos[..., 2] / q.head_pos[..., None, 2], ratio)
    np.testing.assert_allclose(q.head_pos[..., 2], p.head_pos[..., 2] * s[:, None])


def test_time_warp_keeps_the_window_length_and_speed_one_copies_frames() -> None:
    takes = make_takes(4, 60, seed=1)
    warped = TakeSampler(takes, 20, AugmentConfig(speed_min=0.7, speed_max=1.4), seed=0)
    p = warped.sample(16)
    assert p.head_pos.shape == (16, 21, 3) and p.wrist_rot.shape == (16, 21, 2, 3, 3)
    head, hands, _ = window_arrays(p, 9)
    assert head.shape == (16, 20, 18) and hands.shape == (16, 20, 2, 9)
    plain = TakeSampler(takes, 20, AugmentConfig.none(), seed=0)
    p = plain._resample(8)  # speed 1: every frame is a source frame (up to float noise)
    src = np.concatenate([k.head_pose[:, :3] for k in takes])
    d = np.abs(p.head_pos[:, :, None, :] - src[None, None]).sum(-1).min(-1)
    assert d.max() < 1e-5


def test_heading_and_floor_position_do_not_change_model_inputs() -> None:
    p = TakeSampler(make_takes(4, 60, seed=1), 20, AugmentConfig.none(), seed=0).sample(6)
    head, hands, _ = window_arrays(p, 9)
    moved = move_on_floor(p, np.full(6, 1.3), np.tile([2.0, -1.0, 0.0], (6, 1)))
    head_m, hands_m, _ = window_arrays(moved, 9)
    prep = fit_preparation(head, hands, CanonicalisationConfig())
    vis = np.ones(hands.shape[:-1], bool)
    a = prepare_model_inputs(head, hands, vis, prep.norm, prep.canon)
    b = prepare_model_inputs(head_m, hands_m, vis, prep.norm, prep.canon)
    np.testing.assert_allclose(a[0], b[0], atol=1e-4)
    np.testing.assert_allclose(a[1], b[1], atol=1e-4)


def test_head_features_velocities() -> None:
    p = random_poses(2, 5)
    f = head_features(p.head_pos, p.head_rot)
    assert f.shape == (2, 4, 18)
    np.testing.assert_allclose(f[..., 15:18], np.diff(p.head_pos, axis=1))


def test_dataset_balance_shares_windows_between_source_datasets() -> None:
    from types import SimpleNamespace

    import pytest

    from dsposer_ros.data.bandai import source_dataset

    takes = make_takes(4, 60, seed=1) + make_takes(1, 480, seed=2)
    # four short takes of one dataset, one long one of another
    named = [SimpleNamespace(head_pose=k.head_pose, hands=k.hands, num_frames=k.num_frames,
                             name=f"{'big' if i == 4 else 'small'}_take_{i:03d}")
             for i, k in enumerate(takes)]
    assert source_dataset(named[0].name) == "small"
    by_frames = TakeSampler(named, 20, AugmentConfig.none(), dataset_balance=0.0)
    np.testing.assert_allclose(by_frames.weights, [60 / 720] * 4 + [480 / 720])
    balanced = TakeSampler(named, 20, AugmentConfig.none(), dataset_balance=1.0)
    np.testing.assert_allclose(balanced.weights, [0.125] * 4 + [0.5])  # half each, by length
    half = TakeSampler(named, 20, AugmentConfig.none(), dataset_balance=0.5).weights
    assert by_frames.weights[0] < half[0] < balanced.weights[0]
    # unnamed takes are one dataset: balance changes nothing
    np.testing.assert_allclose(
        TakeSampler(takes, 20, AugmentConfig.none(), dataset_balance=1.0).weights,
        by_frames.weights)
    with pytest.raises(ValueError, match="dataset_balance"):
        TakeSampler(named, 20, AugmentConfig.none(), dataset_balance=1.5)
