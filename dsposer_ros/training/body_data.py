"""Body windows for VQ-VAE training, cut on the fly from whole takes (every frame a start).

Materialising stride-1 windows would copy each frame 40 times; instead the takes' frames are kept
once, in the parts of the body vector that do not depend on the window (local rotations, world
pelvis rotation, headset yaw), and each batch is canonicalised in torch exactly as
dsposer_ros.data.body_repr.encode_body does (tests check that they agree).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import bone_offsets, local_rotations
from dsposer_ros.geometry import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix

J = skeleton.NUM_JOINTS


@dataclass
class TakeFrames:
    """Frames of several takes, concatenated; F frames, K takes, S window starts."""

    rot6d: Tensor  # (F, 22, 6) joint 0: world pelvis rotation, others local
    head_yaw: Tensor  # (F,) headset yaw (rad)
    take_of_frame: Tensor  # (F,) int64
    offsets_m: Tensor  # (K, 22, 3) bone offsets per take
    starts: Tensor  # (S,) int64 first frame of every window that fits in its take
    names: tuple[str, ...]  # (K,)
    window: int

    @property
    def num_windows(self) -> int:
        return int(self.starts.shape[0])


def from_arrays(
    takes: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]], window: int, stride: int = 1
) -> TakeFrames:
    """(name, joints (F, 22, 3) m, global rot6d (F, 22, 6), head (F, 18)) per take -> frames.

    Window starts every ``stride`` frames; takes shorter than the window give none.
    """
    rot, yaw, take_of, offsets, starts, names = [], [], [], [], [], []
    first = 0
    for k, (name, joints, rot6d, head) in enumerate(takes):
        glob = rot6d_to_matrix(rot6d)
        local = local_rotations(glob)
        rot.append(matrix_to_rot6d(local))
        yaw.append(np.arctan2(head[:, 1], head[:, 0]))  # as inference.hand_window.canonical_frame
        n = joints.shape[0]
        take_of.append(np.full(n, k))
        offsets.append(bone_offsets(joints, glob))
        starts.append(first + np.arange(0, n - window + 1, stride))
        names.append(name)
        first += n

    def cat(parts: list[np.ndarray], dtype: torch.dtype = torch.float32) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(np.concatenate(parts))).to(dtype)

    return TakeFrames(
        rot6d=cat(rot),
        head_yaw=cat(yaw),
        take_of_frame=cat(take_of, torch.int64),
        offsets_m=torch.from_numpy(np.stack(offsets)).float(),
        starts=cat(starts, torch.int64),
        names=tuple(names),
        window=window,
    )


def batch_windows(data: TakeFrames, starts: Tensor) -> tuple[Tensor, Tensor]:
    """Body vectors (B, T, 132) and bone offsets (B, 22, 3) of the windows at ``starts`` (B,)."""
    frames = starts[:, None] + torch.arange(data.window)  # (B, T)
    last = starts + data.window - 1
    yaw = data.head_yaw[last]  # (B,)
    c, s = torch.cos(yaw)[:, None, None], torch.sin(yaw)[:, None, None]  # rotate by -yaw

    def to_canon(v: Tensor) -> Tensor:  # (B, T, 3) world vectors -> canonical
        x, y = v[..., 0], v[..., 1]
        return torch.stack(
            [c[..., 0] * x + s[..., 0] * y, -s[..., 0] * x + c[..., 0] * y, v[..., 2]], dim=-1
        )

    rot = data.rot6d[frames].clone()  # (B, T, 22, 6)
    rot[:, :, 0, 0:3] = to_canon(rot[:, :, 0, 0:3])
    rot[:, :, 0, 3:6] = to_canon(rot[:, :, 0, 3:6])
    return rot.flatten(2), data.offsets_m[data.take_of_frame[starts]]


def synthetic_takes(
    n_takes: int, frames: int, seed: int = 0
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Smooth random body motions (tests and smoke runs) in the layout of from_arrays."""
    rng = np.random.default_rng(seed)
    offsets = rng.normal(0, 0.15, (J, 3))
    offsets[0] = 0.0
    t = np.arange(frames)[:, None, None] / 30.0
    out = []
    for k in range(n_takes):
        freq = rng.uniform(0.5, 3.0, (1, J, 3))
        amp = rng.uniform(0.0, 0.6, (1, J, 3))
        aa = amp * np.sin(2 * math.pi * freq * t + rng.uniform(0, 6, (1, J, 3)))
        local = axis_angle_to_matrix(aa)  # (F, 22, 3, 3)
        glob = [local[:, 0]]
        pos = [np.concatenate([0.5 * t[:, 0] * rng.normal(size=2), 0.9 + 0 * t[:, 0]], -1)]
        for j in range(1, J):
            p = skeleton.PARENTS[j]
            glob.append(glob[p] @ local[:, j])
            pos.append(pos[p] + glob[p] @ offsets[j])
        g, joints = np.stack(glob, 1), np.stack(pos, 1)
        head = np.zeros((frames, 18))
        head[:, 0:6] = matrix_to_rot6d(g[:, skeleton.HEAD])
        head[:, 12:15] = joints[:, skeleton.HEAD]
        out.append((f"synthetic_{k:03d}", joints, matrix_to_rot6d(g), head))
    return out
