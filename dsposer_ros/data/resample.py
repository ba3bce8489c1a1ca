"""Resampling motion onto the model's frame grid (30 fps) from any source rate.

Output frame k sits at exactly k / fps on the source's clock; a take gives every frame whose time
lies within its span (no extrapolation), so it keeps its length in seconds to within one output
frame. Between source samples i and i + 1, at weight w in [0, 1):
  positions (any float array): linear, v_i + w (v_{i+1} - v_i);
  rotations (xyzw quaternions, or matrices through them): slerp along the shorter arc;
  flags and labels: the nearest sample (w >= 0.5 takes i + 1).
A query that coincides with a source sample (w = 0, within 1e-6 of a source interval) returns that
sample unchanged, so 120 -> 30 and 60 -> 30 fps are plain subsampling and 30 -> 30 is the identity.
No low-pass filter before subsampling: body motion has little content above 15 Hz.

NaN in a source sample stays NaN wherever it has weight, which marks interpolated values as unknown
where either neighbour is unknown (sparse annotations), and queries outside the source's span read
NaN (linear, slerp) or the nearest end sample (nearest).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from dsposer_ros.geometry import matrix_to_quat, normalize, quat_to_matrix

TARGET_FPS: Final = 30.0  # the rate of the training windows, the head signal and the models
_SNAP: Final = 1e-6  # fraction of a source interval (or an output frame) counted as "on" a sample


@dataclass(frozen=True)
class Resampling:
    """Where each of M queries falls among N source samples.

    left (M,) int64: the source sample at or before the query; weight (M,) float64 in [0, 1): the
    position towards left + 1; inside (M,) bool: the query lies within the source's span.
    """

    left: np.ndarray
    weight: np.ndarray
    inside: np.ndarray
    num_source: int

    @property
    def num_frames(self) -> int:
        return int(self.left.shape[0])

    def _right(self) -> np.ndarray:
        return np.minimum(self.left + 1, max(self.num_source - 1, 0))

    def _w(self, ndim: int) -> np.ndarray:
        return self.weight.reshape((-1,) + (1,) * (ndim - 1))

    def linear(self, values: np.ndarray) -> np.ndarray:
        """(N, ...) float samples -> (M, ...) float64, linear between neighbours."""
        v = np.asarray(values, dtype=np.float64)
        lo, hi = v[self.left], v[self._right()]
        w = self._w(v.ndim)
        out = np.where(w > 0, lo + w * (hi - lo), lo)
        out[~self.inside] = np.nan
        return out

    def slerp(self, quats: np.ndarray) -> np.ndarray:
        """(N, ..., 4) xyzw quaternions -> (M, ..., 4) unit ones, slerp between neighbours."""
        q = np.asarray(quats, dtype=np.float64)
        q0, q1 = normalize(q[self.left]), normalize(q[self._right()])
        dot = np.sum(q0 * q1, axis=-1, keepdims=True)
        q1 = np.where(dot < 0, -q1, q1)  # q and -q are one rotation: take the shorter arc
        dot = np.clip(np.abs(dot), 0.0, 1.0)
        theta = np.arccos(dot)
        w = self._w(q.ndim)
        sin = np.sin(theta)
        small = sin < 1e-9  # (nearly) equal neighbours: the linear blend is exact enough
        safe = np.where(small, 1.0, sin)
        a = np.where(small, 1 - w, np.sin((1 - w) * theta) / safe)
        b = np.where(small, w, np.sin(w * theta) / safe)
        out = np.where(w > 0, normalize(a * q0 + b * q1), q0)
        out[~self.inside] = np.nan
        return out

    def rotations(self, matrices: np.ndarray) -> np.ndarray:
        """(N, ..., 3, 3) rotation matrices -> (M, ..., 3, 3), slerp between neighbours."""
        m = np.asarray(matrices, dtype=np.float64)
        out = m[self.left]  # exact on a sample
        between = self.weight > 0
        if between.any():
            sub = Resampling(self.left[between], self.weight[between], self.inside[between],
                             self.num_source)  # fmt: skip
            out[between] = quat_to_matrix(sub.slerp(matrix_to_quat(m)))
        out[~self.inside] = np.nan
        return out

    def nearest(self, values: np.ndarray) -> np.ndarray:
        """(N, ...) samples of any dtype -> (M, ...), the nearest sample (ends outside the span)."""
        v = np.asarray(values)
        return v[np.where(self.weight >= 0.5, self._right(), self.left)]


def resample_at(source_times_s: np.ndarray, query_times_s: np.ndarray) -> Resampling:
    """From samples at increasing ``source_times_s`` to ``query_times_s`` (one clock)."""
    t = np.asarray(source_times_s, dtype=np.float64).ravel()
    q = np.asarray(query_times_s, dtype=np.float64).ravel()
    n = t.shape[0]
    if n == 0:
        z = np.zeros(q.shape[0], dtype=np.int64)
        return Resampling(z, np.zeros(q.shape[0]), np.zeros(q.shape[0], bool), 0)
    if n > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("source times must increase")
    span = t[-1] - t[0]
    tol = _SNAP * (span / (n - 1) if n > 1 else 1.0)
    inside = (q >= t[0] - tol) & (q <= t[-1] + tol)
    left = np.clip(np.searchsorted(t, q, side="right") - 1, 0, max(n - 2, 0))
    if n > 1:
        weight = (q - t[left]) / (t[left + 1] - t[left])
    else:
        weight = np.zeros(q.shape[0])
    up = weight > 1 - _SNAP  # on the right neighbour (or past the last sample): take it exactly
    left = np.where(up, np.minimum(left + 1, n - 1), left)
    weight = np.where(up | (weight < _SNAP), 0.0, weight)
    return Resampling(left.astype(np.int64), weight, inside, n)


def grid_frames(start_s: float, end_s: float, fps: float = TARGET_FPS) -> np.ndarray:
    """(M,) int64 frame numbers k with start_s <= k / fps <= end_s (ends within 1e-6 frame)."""
    first = int(np.ceil(start_s * fps - _SNAP))
    last = int(np.floor(end_s * fps + _SNAP))
    return np.arange(first, last + 1, dtype=np.int64)


def to_grid(source_times_s: np.ndarray, fps: float = TARGET_FPS) -> tuple[np.ndarray, Resampling]:
    """Frame numbers k (times k / fps) covering the source's span, and the resampling to them."""
    t = np.asarray(source_times_s, dtype=np.float64).ravel()
    if t.shape[0] == 0:
        frames = np.zeros(0, dtype=np.int64)
    else:
        frames = grid_frames(float(t[0]), float(t[-1]), fps)
    return frames, resample_at(t, frames / fps)


def uniform(num_frames: int, source_fps: float, fps: float = TARGET_FPS) -> Resampling:
    """Resampling of a take of ``num_frames`` frames at ``source_fps`` (frame i at i / source_fps)
    to frames 0, 1, ... at ``fps``; the identity when the rates are equal."""
    if not (source_fps > 0 and fps > 0):
        raise ValueError(f"frame rates must be positive, got {source_fps} and {fps}")
    _, r = to_grid(np.arange(num_frames) / source_fps, fps)
    return r
