"""Training windows cut from whole takes with augmentations (numpy; no torch needed here).

Per window: a time warp (speed 0.7-1.4x, resampled from the take, so it needs takes, not fixed
windows), left/right mirroring through the skeleton's symmetry, body size (0.8-1.2x about the
floor), heading and position on the floor, and small rig offsets of the headset and wrist frames
(rotation and translation in their own frames). Head features are recomputed from the augmented
poses, so velocities match the new speed and size; visibility is drawn afterwards from the
augmented geometry (signals.visibility_regimes).

Mirroring reflects the world through the x-z plane (M = diag(1, -1, 1)): positions p -> M p,
the headset rotation R -> M R M (x forward, y left, z up again), and the hands swap. A wrist
frame mirrored the same way is not the other wrist's frame in every rig (the Bandai rig's wrist
axes are not mirror images), so a fixed correction C is applied: right' = M R_left M C and
left' = M R_right M (M C^T M), which keeps mirroring twice the identity. C is estimated from
the data (:func:`estimate_wrist_mirror`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.data.bandai import source_dataset
from dsposer_ros.geometry import (
    axis_angle_to_matrix,
    matrix_to_quat,
    matrix_to_rot6d,
    normalize,
    quat_to_matrix,
    rot6d_to_matrix,
    yaw_matrix,
)
from dsposer_ros.signals.tracking import HEAD_DIM, HEAD_POSITION, HEAD_ROT6D, HEAD_ROTVEL6D
from dsposer_ros.signals.tracking import HEAD_VELOCITY as HEAD_VEL

MIRROR = np.diag([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class AugmentConfig:
    speed_min: float = 0.7
    speed_max: float = 1.4
    mirror_prob: float = 0.5
    scale_min: float = 0.8
    scale_max: float = 1.2
    position_m: float = 2.0  # uniform floor shift in x and y
    head_rot_deg: float = 3.0  # std of the headset frame's rotation offset
    head_shift_m: float = 0.02  # std of the headset frame's translation offset (per axis)
    wrist_rot_deg: float = 5.0
    wrist_shift_m: float = 0.015

    @classmethod
    def none(cls) -> AugmentConfig:
        return cls(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass
class Poses:
    """Poses of N windows of T frames, world frame: what augmentation acts on."""

    head_pos: np.ndarray  # (N, T, 3) m
    head_rot: np.ndarray  # (N, T, 3, 3) headset frame
    wrist_pos: np.ndarray  # (N, T, 2, 3) m, 0 = left
    wrist_rot: np.ndarray  # (N, T, 2, 3, 3)


def estimate_wrist_mirror(head_rot: np.ndarray, wrist_rot: np.ndarray) -> np.ndarray:
    """Correction C (3, 3) so that M R_left M C is distributed like R_right.

    The hands' rotations in the head's yaw frame, averaged over many frames, of the mirrored left
    and of the right hand are aligned by the nearest rotation (polar decomposition). head_rot
    (F, 3, 3), wrist_rot (F, 2, 3, 3).
    """
    fwd = head_rot[:, :, 0]
    yaw = np.arctan2(fwd[:, 1], fwd[:, 0])
    local = np.swapaxes(yaw_matrix(yaw), -1, -2)[:, None] @ wrist_rot  # (F, 2, 3, 3)
    left_m = (MIRROR @ local[:, 0] @ MIRROR).mean(0)
    right = local[:, 1].mean(0)
    u, _, vt = np.linalg.svd(left_m.T @ right)
    c = u @ vt
    if np.linalg.det(c) < 0:
        u[:, -1] *= -1
        c = u @ vt
    return c


def mirror(p: Poses, c: np.ndarray) -> Poses:
    """Left/right mirror (see module docstring). Applying it twice gives the input back."""
    m = MIRROR
    wr = m @ p.wrist_rot @ m  # (N, T, 2, 3, 3)
    new_rot = np.stack([wr[..., 1, :, :] @ (m @ c.T @ m), wr[..., 0, :, :] @ c], axis=-3)
    return Poses(p.head_pos @ m, m @ p.head_rot @ m, (p.wrist_pos @ m)[..., ::-1, :], new_rot)


def scale_body(p: Poses, s: np.ndarray) -> Poses:
    """Scale positions about the floor point (x, y of the origin, z = 0) by s (N,)."""
    k = s[:, None, None]
    return Poses(p.head_pos * k, p.head_rot, p.wrist_pos * k[..., None], p.wrist_rot)


def move_on_floor(p: Poses, yaw: np.ndarray, shift: np.ndarray) -> Poses:
    """Rotate about z by yaw (N,) and shift by shift (N, 3)."""
    r = yaw_matrix(yaw)[:, None]  # (N, 1, 3, 3)
    rt = np.swapaxes(r, -1, -2)
    return Poses(
        p.head_pos @ rt[:, 0] + shift[:, None],
        r @ p.head_rot,
        p.wrist_pos @ rt + shift[:, None, None],
        r[:, :, None] @ p.wrist_rot,
    )


def _small_rotations(n: int, std_deg: float, rng: np.random.Generator) -> np.ndarray:
    return axis_angle_to_matrix(rng.normal(0.0, np.deg2rad(std_deg), (n, 3)))


def rig_offsets(p: Poses, cfg: AugmentConfig, rng: np.random.Generator) -> Poses:
    """A fixed small offset of the headset and of each wrist frame per window."""
    n = p.head_pos.shape[0]
    rh = _small_rotations(n, cfg.head_rot_deg, rng)[:, None]  # (N, 1, 3, 3)
    th = rng.normal(0.0, cfg.head_shift_m, (n, 1, 3, 1))
    rw = _small_rotations(2 * n, cfg.wrist_rot_deg, rng).reshape(n, 1, 2, 3, 3)
    tw = rng.normal(0.0, cfg.wrist_shift_m, (n, 1, 2, 3, 1))
    return Poses(
        p.head_pos + (p.head_rot @ th)[..., 0],
        p.head_rot @ rh,
        p.wrist_pos + (p.wrist_rot @ tw)[..., 0],
        p.wrist_rot @ rw,
    )


def head_features(head_pos: np.ndarray, head_rot: np.ndarray) -> np.ndarray:
    """Head features (N, T, 18) of frames 1..T from T + 1 poses (frame 0 gives the velocity)."""
    out = np.empty((*head_pos.shape[:-2], head_pos.shape[-2] - 1, HEAD_DIM))
    out[..., HEAD_ROT6D] = matrix_to_rot6d(head_rot[..., 1:, :, :])
    rel = np.swapaxes(head_rot[..., :-1, :, :], -1, -2) @ head_rot[..., 1:, :, :]
    out[..., HEAD_ROTVEL6D] = matrix_to_rot6d(rel)
    out[..., HEAD_POSITION] = head_pos[..., 1:, :]
    out[..., HEAD_VEL] = head_pos[..., 1:, :] - head_pos[..., :-1, :]
    return out


class TakeSampler:
    """Draws augmented windows of T frames from whole takes.

    takes: objects with head_pose (F, 7) [position, quaternion xyzw] and hands (F, 2, 9)
    [wrist position, 6D rotation] (data.windows.Take). Takes are drawn in proportion to their
    length times (frames of their source dataset)^-dataset_balance: 0 draws every frame alike,
    so the biggest dataset dominates; 1 gives each source dataset (the take name's prefix
    before "_") the same share of windows. A window needs T + 1 source frames at its speed (one
    more for the first velocity).
    """

    def __init__(self, takes: list, window: int, cfg: AugmentConfig, seed: int = 0,
                 dataset_balance: float = 0.0) -> None:
        if not 0.0 <= dataset_balance <= 1.0:
            raise ValueError(f"dataset_balance must be in [0, 1], got {dataset_balance}")
        usable = [k for k in takes if k.num_frames >= window + 2]
        self.window, self.cfg = window, cfg
        self.rng = np.random.default_rng(seed)
        self.lengths = np.array([k.num_frames for k in usable])
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]])
        head_pose = np.concatenate([k.head_pose for k in usable]).astype(np.float64)
        hands = np.concatenate([k.hands for k in usable]).astype(np.float64)
        self.head_pos, self.head_quat = head_pose[:, :3], normalize(head_pose[:, 3:])
        self.wrist_pos = hands[..., :3]
        self.wrist_quat = matrix_to_quat(rot6d_to_matrix(hands[..., 3:9]))
        self.mirror_c = estimate_wrist_mirror(
            quat_to_matrix(self.head_quat[::5]), rot6d_to_matrix(hands[::5, :, 3:9])
        )
        source = np.array([source_dataset(getattr(k, "name", "")) for k in usable])
        per_source = {g: self.lengths[source == g].sum() for g in set(source)}
        share = np.array([float(per_source[g]) for g in source]) ** -dataset_balance
        self.weights = self.lengths * share / (self.lengths * share).sum()

    def _resample(self, n: int) -> Poses:
        t, cfg, rng = self.window, self.cfg, self.rng
        take = rng.choice(len(self.lengths), size=n, p=self.weights)
        length = self.lengths[take]
        speed = np.exp(rng.uniform(np.log(cfg.speed_min), np.log(cfg.speed_max), n))
        speed = np.minimum(speed, (length - 1) / t)  # short takes: as fast as fits
        start = np.floor(rng.uniform(0, 1, n) * (length - 1 - speed * t))  # on a frame
        src = start[:, None] + speed[:, None] * np.arange(t + 1)  # (N, T+1) fractional frames
        i0 = np.minimum(np.floor(src).astype(np.int64), (length - 2)[:, None])
        w = src - i0  # (N, T+1)
        g0 = self.starts[take][:, None] + i0
        g1 = g0 + 1

        def lerp(a: np.ndarray) -> np.ndarray:
            wb = w.reshape(w.shape + (1,) * (a.ndim - 1))
            return (1 - wb) * a[g0] + wb * a[g1]

        def nlerp(q: np.ndarray) -> np.ndarray:
            q0, q1 = q[g0], q[g1]
            q1 = np.where(np.sum(q0 * q1, -1, keepdims=True) < 0, -q1, q1)
            wb = w.reshape(w.shape + (1,) * (q.ndim - 1))
            return quat_to_matrix(normalize((1 - wb) * q0 + wb * q1))

        return Poses(
            lerp(self.head_pos), nlerp(self.head_quat), lerp(self.wrist_pos), nlerp(self.wrist_quat)
        )

    def sample(self, n: int) -> Poses:
        """n augmented windows of T + 1 frames (the first only for velocities)."""
        cfg, rng = self.cfg, self.rng
        p = self._resample(n)
        flip = rng.random(n) < cfg.mirror_prob
        if flip.any():
            m = mirror(
                Poses(p.head_pos[flip], p.head_rot[flip], p.wrist_pos[flip], p.wrist_rot[flip]),
                self.mirror_c,
            )
            p.head_pos[flip], p.head_rot[flip] = m.head_pos, m.head_rot
            p.wrist_pos[flip], p.wrist_rot[flip] = m.wrist_pos, m.wrist_rot
        p = scale_body(p, rng.uniform(cfg.scale_min, cfg.scale_max, n))
        shift = np.zeros((n, 3))
        shift[:, :2] = rng.uniform(-cfg.position_m, cfg.position_m, (n, 2))
        p = move_on_floor(p, rng.uniform(-np.pi, np.pi, n), shift)
        if cfg.head_rot_deg or cfg.head_shift_m or cfg.wrist_rot_deg or cfg.wrist_shift_m:
            p = rig_offsets(p, cfg, rng)
        return p


def window_arrays(p: Poses, hand_dim: int) -> tuple[np.ndarray, np.ndarray, Poses]:
    """Head features (N, T, 18), hands (N, T, 2, D) and the poses of frames 1..T."""
    head = head_features(p.head_pos, p.head_rot)
    cut = Poses(p.head_pos[:, 1:], p.head_rot[:, 1:], p.wrist_pos[:, 1:], p.wrist_rot[:, 1:])
    hands = cut.wrist_pos
    if hand_dim == 9:
        hands = np.concatenate([hands, matrix_to_rot6d(cut.wrist_rot)], axis=-1)
    return head, hands, cut
