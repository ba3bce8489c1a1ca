"""Field-of-view visibility of the hands from the headset.

Cone model (the paper's AMASS protocol): a hand is visible when the angle between the headset's
forward axis (x of the headset frame, see signals.tracking) and the head -> wrist vector is at most
half the full cone angle (default 90 deg full angle, i.e. 45 deg half-angle).

Rectangular model (a camera): visible when the wrist lies inside a horizontal x vertical field of
view, given as angles or as pinhole intrinsics + image size, optionally pitched down relative to
the headset. Both can be combined (visible = inside both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.geometry import axis_rotation

DEFAULT_CONE_DEG = 90.0


@dataclass(frozen=True)
class RectFov:
    """A camera's rectangular field of view in the headset frame.

    horizontal_deg / vertical_deg: full angles for an ideal centred camera (used when no
    intrinsics are given). Intrinsics (fx, fy, cx, cy in pixels, width, height) override them.
    pitch_down_deg: the camera's downward tilt relative to the headset's forward axis.
    """

    horizontal_deg: float = 110.0
    vertical_deg: float = 110.0
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    width: int | None = None
    height: int | None = None
    pitch_down_deg: float = 0.0

    @classmethod
    def from_intrinsics(
        cls, k: np.ndarray, width: int, height: int, pitch_down_deg: float = 0.0
    ) -> RectFov:
        """From a 3x3 camera matrix K and the image size in pixels."""
        k = np.asarray(k, dtype=np.float64)
        return cls(
            fx=float(k[0, 0]), fy=float(k[1, 1]), cx=float(k[0, 2]), cy=float(k[1, 2]),
            width=int(width), height=int(height), pitch_down_deg=pitch_down_deg,
        )  # fmt: skip

    def contains(self, points_hmd: np.ndarray) -> np.ndarray:
        """(..., 3) points in the headset frame (x fwd, y left, z up) -> (...,) bool."""
        p = np.asarray(points_hmd, dtype=np.float64)
        if self.pitch_down_deg:
            # Express in the pitched camera's frame: rotate by +pitch about y (nose down).
            r = axis_rotation("y", np.deg2rad(self.pitch_down_deg))
            p = p @ r  # row vectors: p_cam = R^T p
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        ahead = x > 1e-6
        xs = np.where(ahead, x, 1.0)
        if self.fx is not None:
            if None in (self.fy, self.cx, self.cy, self.width, self.height):
                raise ValueError("pinhole RectFov needs fx, fy, cx, cy, width and height")
            # optical frame: x right = -y, y down = -z, z forward = x
            u = self.fx * (-y / xs) + self.cx  # type: ignore[operator]
            v = self.fy * (-z / xs) + self.cy  # type: ignore[operator]
            inside = (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)  # type: ignore[operator]
            return ahead & inside
        h = np.abs(np.arctan2(y, xs)) <= np.deg2rad(self.horizontal_deg) / 2
        v = np.abs(np.arctan2(z, xs)) <= np.deg2rad(self.vertical_deg) / 2
        return ahead & h & v


@dataclass(frozen=True)
class FovConfig:
    """Visibility model: a cone (full angle, None to disable) and/or a rectangular camera FoV."""

    cone_deg: float | None = DEFAULT_CONE_DEG
    rect: RectFov | None = None


def cone_visible(
    head_pos: np.ndarray, forward: np.ndarray, hand_pos: np.ndarray, cone_deg: float = 90.0
) -> np.ndarray:
    """Cone test: head_pos (..., 3), forward (..., 3), hand_pos (..., H, 3) -> (..., H) bool."""
    d = np.asarray(hand_pos, dtype=np.float64) - np.asarray(head_pos)[..., None, :]
    f = np.asarray(forward, dtype=np.float64)[..., None, :]
    norm = np.linalg.norm(d, axis=-1) * np.linalg.norm(f, axis=-1)
    cos = np.sum(d * f, axis=-1) / np.maximum(norm, 1e-12)
    return cos >= np.cos(np.deg2rad(cone_deg) / 2)


def hands_visible(
    head_pos: np.ndarray,
    hmd_rot: np.ndarray,
    hand_pos: np.ndarray,
    config: FovConfig | None = None,
) -> np.ndarray:
    """Visibility of each hand.

    head_pos (..., 3), hmd_rot (..., 3, 3) headset rotation (x forward), hand_pos (..., 2, 3) wrist
    positions, all in the world frame -> (..., 2) bool.
    """
    config = config or FovConfig()
    hmd_rot = np.asarray(hmd_rot, dtype=np.float64)
    visible = np.ones(np.asarray(hand_pos).shape[:-1], dtype=bool)
    if config.cone_deg is not None:
        visible &= cone_visible(head_pos, hmd_rot[..., :, 0], hand_pos, config.cone_deg)
    if config.rect is not None:
        d = np.asarray(hand_pos, dtype=np.float64) - np.asarray(head_pos)[..., None, :]
        local = np.einsum("...ba,...hb->...ha", hmd_rot, d)  # R^T d per hand
        visible &= config.rect.contains(local)
    return visible


def visibility_counts(visible: np.ndarray) -> np.ndarray:
    """(N, 2) bool -> (3,) share of frames with 0, 1 and 2 hands visible."""
    n = np.asarray(visible).reshape(-1, 2).sum(axis=-1)
    return np.bincount(n, minlength=3)[:3] / max(len(n), 1)
