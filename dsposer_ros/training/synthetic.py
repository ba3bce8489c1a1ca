"""Synthetic motion windows with the layout of dsposer_ros.data.windows (tests and smoke runs).

Numpy only (lives here because only training and tests use it). A wearer walks a smooth path,
turns the head, swings both hands; visibility is a 90 deg cone around the head's x axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SyntheticWindows:
    head: np.ndarray  # (N, T, 18)
    hands: np.ndarray  # (N, T, 2, D)
    visible: np.ndarray  # (N, T, 2) bool


def _rz(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.zeros((*yaw.shape, 3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1.0
    return r


def _ry(pitch: np.ndarray) -> np.ndarray:
    c, s = np.cos(pitch), np.sin(pitch)
    r = np.zeros((*pitch.shape, 3, 3))
    r[..., 0, 0], r[..., 0, 2], r[..., 2, 0], r[..., 2, 2], r[..., 1, 1] = c, s, -s, c, 1.0
    return r


def _six_d(r: np.ndarray) -> np.ndarray:
    return np.concatenate([r[..., :, 0], r[..., :, 1]], axis=-1)


def make_windows(n: int, window: int = 40, hand_dim: int = 9, seed: int = 0,
                 fov_deg: float = 90.0) -> SyntheticWindows:
    """n windows of `window` frames at 30 fps."""
    rng = np.random.default_rng(seed)
    t = np.arange(window + 1)[None, :] / 30.0  # one extra frame for velocities
    yaw0 = rng.uniform(-np.pi, np.pi, (n, 1))
    yaw = yaw0 + rng.normal(0, 0.6, (n, 1)) * np.sin(rng.uniform(0.3, 1.5, (n, 1)) * t)
    pitch = 0.35 + 0.35 * np.sin(rng.uniform(0.5, 2.0, (n, 1)) * t + rng.uniform(0, 6, (n, 1)))
    speed = rng.uniform(0, 1.5, (n, 1))
    start = rng.uniform(-3, 3, (n, 1, 3))
    start[..., 2] = 1.6 + rng.normal(0, 0.05, (n, 1))
    pos = start + np.stack([np.cos(yaw0) * speed * t, np.sin(yaw0) * speed * t,
                            0.02 * np.sin(6 * t) + 0 * yaw0], -1)
    r_head = _rz(yaw) @ _ry(pitch)  # (n, T+1, 3, 3)
    rotvel = np.swapaxes(r_head[:, :-1], -1, -2) @ r_head[:, 1:]
    head = np.concatenate([_six_d(r_head[:, 1:]), _six_d(rotvel), pos[:, 1:],
                           pos[:, 1:] - pos[:, :-1]], -1)
    # hands swing in the body (yaw) frame: forward/back and up/down, in anti-phase
    freq = rng.uniform(2, 8, (n, 1))
    phase = rng.uniform(0, 6, (n, 1))
    amp = rng.uniform(0.05, 0.4, (n, 1))
    hands = np.zeros((n, window, 2, hand_dim))
    for h, side in ((0, 1.0), (1, -1.0)):
        sw = amp * np.sin(freq * t[:, 1:] + phase + np.pi * h)
        local = np.stack([0.25 + sw, side * 0.25 + 0 * sw, -0.55 + 0.8 * np.abs(sw)], -1)
        world = (_rz(yaw[:, 1:]) @ local[..., None])[..., 0] + pos[:, 1:]
        hands[:, :, h, :3] = world
        if hand_dim == 9:
            hands[:, :, h, 3:] = _six_d(_rz(yaw[:, 1:]) @ _ry(sw))
    fwd = r_head[:, 1:, :, 0]  # (n, T, 3) head x axis
    vec = hands[..., :3] - pos[:, 1:, None, :]
    cosang = (vec * fwd[:, :, None]).sum(-1) / np.linalg.norm(vec, axis=-1)
    visible = cosang >= np.cos(np.deg2rad(fov_deg / 2))
    return SyntheticWindows(head=head.astype(np.float32), hands=hands.astype(np.float32),
                            visible=visible)


@dataclass
class SyntheticTake:
    """A take-like record for training.augment.TakeSampler (head_pose, 9-D hands)."""

    head_pose: np.ndarray  # (F, 7) position + quaternion xyzw
    hands: np.ndarray  # (F, 2, 9)

    @property
    def num_frames(self) -> int:
        return int(self.head_pose.shape[0])


def make_takes(n: int, length: int = 120, seed: int = 0) -> list[SyntheticTake]:
    """n synthetic takes of `length` frames (one long synthetic window each)."""
    from dsposer_ros.geometry import matrix_to_quat, rot6d_to_matrix

    w = make_windows(n, length, 9, seed=seed)
    quat = matrix_to_quat(rot6d_to_matrix(w.head[..., 0:6].astype(np.float64)))
    pose = np.concatenate([w.head[..., 12:15], quat], -1)
    return [SyntheticTake(pose[i], w.hands[i]) for i in range(n)]
