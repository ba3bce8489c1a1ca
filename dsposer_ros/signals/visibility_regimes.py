"""Visibility regimes: which frames of a window a hand is seen in, for training and evaluation.

A headset sees a hand in very different patterns: the paper's 90 deg cone (a few % of frames),
wider or narrower cones, a pitched camera rectangle (most of the frames where the hands are in
front), the headset's own hand tracking (long spans with dropouts) or anything in between. The
imputer must be trained and evaluated on all of them, so each regime is one function here:

    geometric (need the head pose and the wrists): cone_mask, camera_mask
    temporal (need only the shape): random_spans(share), device_spans

All take / return arrays over windows: head_pos (N, T, 3), hmd_rot (N, T, 3, 3) headset frame
(x forward, z up), wrist_pos (N, T, 2, 3), world frame, metres -> visible (N, T, 2) bool.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from dsposer_ros.signals.visibility import FovConfig, RectFov, hands_visible

# The bundled egocentric bag's virtual camera (bags/converters/egocentric_render.EgocentricCamera):
# 480 x 360 pinhole, 90 deg horizontal, pitched 35 deg down.
EGOCENTRIC_WIDTH: Final = 480
EGOCENTRIC_HEIGHT: Final = 360
EGOCENTRIC_HFOV_DEG: Final = 90.0
EGOCENTRIC_PITCH_DEG: Final = 35.0


def egocentric_camera(
    pitch_down_deg: float = EGOCENTRIC_PITCH_DEG, hfov_deg: float = EGOCENTRIC_HFOV_DEG
) -> RectFov:
    """The egocentric bag's camera rectangle (optionally with another pitch / field of view)."""
    f = 0.5 * EGOCENTRIC_WIDTH / np.tan(np.deg2rad(hfov_deg) / 2)
    k = np.array([[f, 0, EGOCENTRIC_WIDTH / 2], [0, f, EGOCENTRIC_HEIGHT / 2], [0, 0, 1]])
    return RectFov.from_intrinsics(k, EGOCENTRIC_WIDTH, EGOCENTRIC_HEIGHT, pitch_down_deg)


def cone_mask(
    head_pos: np.ndarray, hmd_rot: np.ndarray, wrist_pos: np.ndarray, cone_deg: float = 90.0
) -> np.ndarray:
    """Hands inside a cone of full angle cone_deg around the headset's forward axis."""
    return hands_visible(head_pos, hmd_rot, wrist_pos, FovConfig(cone_deg=cone_deg))


def camera_mask(
    head_pos: np.ndarray, hmd_rot: np.ndarray, wrist_pos: np.ndarray, camera: RectFov | None = None
) -> np.ndarray:
    """Hands inside a (pitched) camera rectangle; default: the egocentric bag's camera."""
    cfg = FovConfig(cone_deg=None, rect=camera or egocentric_camera())
    return hands_visible(head_pos, hmd_rot, wrist_pos, cfg)


def _alternating_runs(
    shape: tuple[int, ...],
    t: int,
    mean_on: np.ndarray,
    mean_off: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """On/off runs with geometric lengths along a time axis: (*shape, T) bool.

    mean_on / mean_off broadcast to shape (frames per run, >= 1). The first run starts in a
    random phase, so the visible share is the same at every frame on average.
    """
    p_on_to_off = 1.0 / np.maximum(mean_on, 1.0)
    p_off_to_on = 1.0 / np.maximum(mean_off, 1.0)
    share = mean_on / np.maximum(mean_on + mean_off, 1e-9)
    state = rng.random(shape) < share
    out = np.empty((*shape, t), dtype=bool)
    u = rng.random((*shape, t))
    for i in range(t):
        out[..., i] = state
        flip = np.where(state, u[..., i] < p_on_to_off, u[..., i] < p_off_to_on)
        state = state ^ flip
    return out


def random_spans(
    n: int, t: int, share: float | np.ndarray, rng: np.random.Generator, cycle_frames: float = 12.0
) -> np.ndarray:
    """Random visible spans with a given expected visible share per (window, hand): (n, T, 2).

    share: scalar or (n, 2) in [0, 1]. Runs alternate with geometric lengths, one on + off cycle
    lasting cycle_frames on average (12 frames = 0.4 s at 30 fps).
    """
    share = np.broadcast_to(np.clip(np.asarray(share, np.float64), 0.0, 1.0), (n, 2))
    mean_on = np.where(share >= 1.0, 1e9, share * cycle_frames)
    mean_off = np.where(share <= 0.0, 1e9, (1 - share) * cycle_frames)
    runs = _alternating_runs((n, 2), t, mean_on, mean_off, rng)  # (n, 2, T)
    runs &= share[..., None] > 0
    return np.swapaxes(runs, 1, 2)


def device_spans(
    n: int,
    t: int,
    rng: np.random.Generator,
    mean_on_frames: float = 45.0,
    mean_off_frames: float = 20.0,
) -> np.ndarray:
    """Headset hand tracking: long tracked spans, dropouts of ~0.7 s (n, T, 2)."""
    runs = _alternating_runs(
        (n, 2), t, np.full((n, 2), mean_on_frames), np.full((n, 2), mean_off_frames), rng
    )
    return np.swapaxes(runs, 1, 2)


@dataclass(frozen=True)
class RegimeMix:
    """Training mixture of regimes; each (window, hand) draws one regime with these weights.

    The cone angle is drawn from [cone_min_deg, cone_max_deg], the camera pitch from
    [pitch_min_deg, pitch_max_deg] and the random-span share from [0, span_max_share].
    """

    cone90: float = 0.2
    cone_range: float = 0.15
    camera: float = 0.15
    device: float = 0.15
    random: float = 0.35
    cone_min_deg: float = 60.0
    cone_max_deg: float = 120.0
    pitch_min_deg: float = 15.0
    pitch_max_deg: float = 45.0
    span_max_share: float = 0.8

    def weights(self) -> np.ndarray:
        w = np.array([self.cone90, self.cone_range, self.camera, self.device, self.random])
        return w / w.sum()


def sample_mixed(
    head_pos: np.ndarray,
    hmd_rot: np.ndarray,
    wrist_pos: np.ndarray,
    rng: np.random.Generator,
    mix: RegimeMix | None = None,
) -> np.ndarray:
    """Visibility (N, T, 2) with each (window, hand) in a regime drawn from the mixture."""
    mix = mix or RegimeMix()
    n, t = head_pos.shape[:2]
    cone_deg = rng.uniform(mix.cone_min_deg, mix.cone_max_deg)
    pitch = rng.uniform(mix.pitch_min_deg, mix.pitch_max_deg)
    share = rng.uniform(0.0, mix.span_max_share, size=(n, 2))
    masks = np.stack(
        [
            cone_mask(head_pos, hmd_rot, wrist_pos, 90.0),
            cone_mask(head_pos, hmd_rot, wrist_pos, cone_deg),
            camera_mask(head_pos, hmd_rot, wrist_pos, egocentric_camera(pitch)),
            device_spans(n, t, rng),
            random_spans(n, t, share, rng),
        ]
    )  # (5, N, T, 2)
    pick = rng.choice(len(masks), size=(n, 2), p=mix.weights())  # (N, 2)
    return np.take_along_axis(masks, pick[None, :, None, :], axis=0)[0]
