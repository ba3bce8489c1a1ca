"""One Euro filter (Casiez, Roussel and Vogel, CHI 2012) over arrays of positions, by stamps.

An exponential low-pass whose cut-off rises with speed: nearly still joints are smoothed hard
(sample-to-sample flicker of a generative model goes), fast ones hardly at all (little lag where
the motion is real). Causal: each output depends on the inputs so far only. Irregular stamps are
fine (the smoothing factor follows each step's dt); a step back in time or a gap longer than
`max_gap_s` starts again from the new sample. No rclpy here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt_s)


@dataclass
class OneEuroFilter:
    """Filter arrays of shape (..., 3): the speed that sets the cut-off is per point (last axis).

    min_cutoff_hz: cut-off at rest (lower: smoother, more lag at low speed).
    beta: how fast the cut-off rises with speed (s/m: cut-off += beta * speed in m/s).
    derivative_cutoff_hz: low-pass of the speed estimate itself.
    """

    min_cutoff_hz: float = 3.0
    beta: float = 1.0
    derivative_cutoff_hz: float = 1.0
    max_gap_s: float = 0.5
    _x: np.ndarray | None = field(default=None, init=False)
    _dx: np.ndarray | None = field(default=None, init=False)
    _stamp_ns: int | None = field(default=None, init=False)

    def reset(self) -> None:
        self._x = self._dx = None
        self._stamp_ns = None

    def __call__(self, x: np.ndarray, stamp_ns: int) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        dt = None if self._stamp_ns is None else (stamp_ns - self._stamp_ns) * 1e-9
        if (self._x is None or self._x.shape != x.shape or dt is None or dt <= 0
                or dt > self.max_gap_s or not np.isfinite(self._x).all()):  # fmt: skip
            self._x, self._dx, self._stamp_ns = x.copy(), np.zeros_like(x), stamp_ns
            return x.copy()
        dx = (x - self._x) / dt
        self._dx = self._dx + _alpha(self.derivative_cutoff_hz, dt) * (dx - self._dx)
        speed = np.linalg.norm(self._dx, axis=-1, keepdims=True)
        a = _alpha(self.min_cutoff_hz + self.beta * speed, dt)
        self._x = self._x + a * (x - self._x)
        self._stamp_ns = stamp_ns
        return self._x.copy()


# The body generator node's default derivative cutoff (smoothing_derivative_cutoff_hz).
NODE_DERIVATIVE_CUTOFF_HZ = 5.0


def parse_one_euro(text: str) -> tuple[float, float, float] | None:
    """ "off" or "MIN_CUTOFF_HZ:BETA[:DERIVATIVE_CUTOFF_HZ]" (the benchmarks' and the sweep's
    syntax; the derivative cutoff defaults to the node's) -> the filter's parameters, or None."""
    if text == "off":
        return None
    values = [float(v) for v in text.split(":")]
    if not 2 <= len(values) <= 3 or min(values) < 0:
        raise ValueError(f"bad smoothing {text!r}: MIN_CUTOFF_HZ:BETA[:DERIVATIVE_CUTOFF_HZ]")
    return (values[0], values[1], values[2] if len(values) == 3 else NODE_DERIVATIVE_CUTOFF_HZ)
