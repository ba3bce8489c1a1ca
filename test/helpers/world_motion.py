"""Moving a whole window of features to another place and heading (invariance tests)."""

from __future__ import annotations

import numpy as np


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def move_world(head: np.ndarray, hands: np.ndarray, a: float, shift: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Rotate the world by Rz(a) and translate by shift, feature by feature."""
    r = rz(a)
    h, g = head.copy(), hands.copy()
    for sl in (slice(0, 3), slice(3, 6), slice(15, 18)):
        h[..., sl] = head[..., sl] @ r.T
    h[..., 12:15] = head[..., 12:15] @ r.T + shift
    g[..., 0:3] = hands[..., 0:3] @ r.T + shift
    if hands.shape[-1] == 9:
        g[..., 3:6] = hands[..., 3:6] @ r.T
        g[..., 6:9] = hands[..., 6:9] @ r.T
    return h, g
