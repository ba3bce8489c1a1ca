"""Training-free hand prior the imputer refines (numpy only; shared by training and inference).

Where a hand was seen somewhere in the window, the prior is linear interpolation between its
observations (held at the ends), of world positions or, for a model trained with prior kind
"head_relative", of the hand's offset from the head in the head's yaw frame; where it was never
seen, it is the head-relative mean: the mean hand vector in the head's yaw frame (fitted on
training data), placed at the head's pose of each frame. The imputer predicts a residual around
this prior, and gets the gap to the nearest observation as an input, so next to observations it
starts from interpolation and far from them from what the head tells.

Layouts: head (..., T, 18) (signals.tracking), hands (..., T, 2, D) world frame, D = 9 or 3,
visible (..., T, 2) bool. Gap features (..., T, 2, 3) = [visible, frames since the previous
observation / T, frames to the next / T], both 1 where there is none.
"""

from __future__ import annotations

import numpy as np

from dsposer_ros.inference.hand_window import (
    HEAD_POSITION,
    HEAD_ROT6D,
    CanonicalFrame,
    Normalisation,
    canonicalise_hands,
)

GAP_FEATURES = 3
PRIOR_KINDS = ("world", "head_relative")


def head_yaw(head: np.ndarray, forward_axis: int = 0) -> np.ndarray:
    """Yaw (..., T) of the headset's forward axis per frame."""
    col = head[..., HEAD_ROT6D][..., 3 * forward_axis : 3 * forward_axis + 3]
    return np.arctan2(col[..., 1], col[..., 0])


def _rotate_blocks(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate every 3-vector block of v (..., D) about z by yaw (broadcast to v[..., 0])."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = v.astype(np.float64, copy=True)
    for k in range(0, v.shape[-1], 3):
        x, y = v[..., k], v[..., k + 1]
        out[..., k], out[..., k + 1] = c * x - s * y, s * x + c * y
    return out


def fit_head_relative_mean(
    head: np.ndarray, hands: np.ndarray, forward_axis: int = 0
) -> np.ndarray:
    """Mean hand vector per hand in the head's yaw frame, relative to the head: (2, D)."""
    yaw = head_yaw(head, forward_axis)[..., None]  # (..., T, 1)
    rel = hands.astype(np.float64, copy=True)
    rel[..., 0:3] -= head[..., None, HEAD_POSITION]
    local = _rotate_blocks(rel, -yaw)
    return local.reshape(-1, 2, hands.shape[-1]).mean(0)


def head_relative_prior(head: np.ndarray, offsets: np.ndarray, forward_axis: int = 0) -> np.ndarray:
    """Hands (..., T, 2, D) = the head-relative mean placed at each frame's head pose."""
    yaw = head_yaw(head, forward_axis)[..., None]  # (..., T, 1)
    local = np.broadcast_to(offsets, (*head.shape[:-1], *offsets.shape))
    world = _rotate_blocks(local, yaw)
    world[..., 0:3] += head[..., None, HEAD_POSITION]
    return world


def observation_neighbours(visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the last observation at or before t and the first at or after t, along axis -2
    of visible (..., T, 2); -1 where there is none."""
    t = visible.shape[-2]
    idx = np.arange(t)[:, None]
    prev = np.maximum.accumulate(np.where(visible, idx, -1), axis=-2)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(visible, idx, t), -2), axis=-2), -2)
    return prev, np.where(nxt == t, -1, nxt)


def interpolate_observations(
    hands: np.ndarray, visible: np.ndarray, fallback: np.ndarray
) -> np.ndarray:
    """Linear interpolation between observations, held at the ends; fallback where a hand has
    no observation in the window. hands, fallback (..., T, 2, D); visible (..., T, 2)."""
    prev, nxt = observation_neighbours(visible)
    before = np.where(prev >= 0, prev, nxt)
    after = np.where(nxt >= 0, nxt, prev)
    anchored = before >= 0
    before, after = np.maximum(before, 0), np.maximum(after, 0)
    t = np.arange(visible.shape[-2])[:, None]
    span = (after - before).astype(np.float64)
    w = np.where(span > 0, (t - before) / np.where(span > 0, span, 1.0), 0.0)[..., None]
    h_before = np.take_along_axis(hands, before[..., None], axis=-3)
    h_after = np.take_along_axis(hands, after[..., None], axis=-3)
    lin = (1 - w) * h_before + w * h_after
    return np.where(anchored[..., None], lin, fallback)


def head_relative_interpolation(
    head: np.ndarray, hands: np.ndarray, visible: np.ndarray, offsets: np.ndarray,
    forward_axis: int = 0,
) -> np.ndarray:
    """Linear interpolation of each hand relative to the head, in the head's yaw frame (held at
    the ends), placed back at each frame's head pose; the head-relative mean where a hand has no
    observation. A hand moves with the body: when the wearer walks or turns during a gap, its
    offset from the head changes far less than its world position."""
    yaw = head_yaw(head, forward_axis)[..., None]  # (..., T, 1)
    rel = np.where(visible[..., None], hands, 0.0).astype(np.float64, copy=True)
    rel[..., 0:3] -= head[..., None, HEAD_POSITION]
    local = interpolate_observations(_rotate_blocks(rel, -yaw), visible, np.zeros_like(rel))
    world = _rotate_blocks(local, yaw)
    world[..., 0:3] += head[..., None, HEAD_POSITION]
    anchored = visible.any(-2, keepdims=True)[..., None]
    return np.where(anchored, world, head_relative_prior(head, offsets, forward_axis))


def hold_observations(hands: np.ndarray, visible: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Hold the last observation (the first one before any); fallback where a hand has none."""
    prev, nxt = observation_neighbours(visible)
    src = np.where(prev >= 0, prev, nxt)
    held = np.take_along_axis(hands, np.maximum(src, 0)[..., None], axis=-3)
    return np.where((src >= 0)[..., None], held, fallback)


def gap_features(visible: np.ndarray) -> np.ndarray:
    """[visible, frames since the previous observation / T, frames to the next / T] (..., T, 2, 3);
    the distances are 1 where there is no observation on that side."""
    t = visible.shape[-2]
    prev, nxt = observation_neighbours(visible)
    idx = np.arange(t)[:, None]
    d_prev = np.where(prev >= 0, idx - prev, t) / t
    d_next = np.where(nxt >= 0, nxt - idx, t) / t
    return np.stack([visible.astype(np.float64), d_prev, d_next], axis=-1)


def hand_prior(
    head: np.ndarray,
    hands: np.ndarray,
    visible: np.ndarray,
    offsets: np.ndarray,
    forward_axis: int = 0,
    kind: str = "world",
) -> np.ndarray:
    """The prior (..., T, 2, D): interpolation where the hand was seen, else head-relative.
    kind: "world" interpolates world positions, "head_relative" the hands relative to the head
    (head_relative_interpolation)."""
    if kind == "head_relative":
        return head_relative_interpolation(head, hands, visible, offsets, forward_axis)
    if kind != "world":
        raise ValueError(f"prior kind must be one of {PRIOR_KINDS}, got {kind!r}")
    safe = np.where(visible[..., None], hands, 0.0)
    fallback = head_relative_prior(head, offsets, forward_axis)
    return interpolate_observations(safe, visible, fallback)


def prior_inputs(
    head: np.ndarray,
    hands: np.ndarray,
    visible: np.ndarray,
    offsets: np.ndarray,
    norm: Normalisation,
    frame: CanonicalFrame,
    forward_axis: int = 0,
    prior: np.ndarray | None = None,
    kind: str = "world",
) -> tuple[np.ndarray, np.ndarray]:
    """The residual imputer's extra inputs: prior (..., T, 2, D) normalised in the canonical
    frame (as the hands) and gap features (..., T, 2, 3), both float32. prior: hand_prior's
    world-frame result, where the caller has computed it already."""
    if prior is None:
        prior = hand_prior(head, hands, visible, offsets, forward_axis, kind)
    prior_n = (canonicalise_hands(prior, frame) - norm.hand_mean) / norm.hand_std
    return prior_n.astype(np.float32), gap_features(visible).astype(np.float32)
