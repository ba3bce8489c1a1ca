"""Headset coordinate conventions, converted once at the graph's boundary (numpy only).

Every node inside the graph works in REP 103 (x forward, y left, z up, right-handed, metres).
Headset drivers publish in their engine's convention instead; each is one change of basis C
(rows: REP 103's x, y, z axes written in the source's axes):

    rep103    x forward, y left, z up (right-handed)         ROS drivers, our bags
    openxr    x right, y up, -z forward (right-handed)       OpenXR runtimes (Quest, PICO, Vive)
    steamvr   x right, y up, -z forward (right-handed)       OpenVR / SteamVR (same axes as OpenXR)
    unity     x right, y up, z forward (left-handed)         Unity's Transform / XR plugins

A position p maps to C p. An orientation R (the device's local axes in the world, both in the
source's convention) maps to C R C^T, which converts the local axes as well: a headset that looks
along OpenXR's -z has its REP 103 x axis forward. For the left-handed Unity, C is a reflection
(det -1) and C R C^T is still a proper rotation.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from dsposer_ros.errors import DsposerError
from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix

_OPENXR = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
BASES: Final[dict[str, np.ndarray]] = {
    "rep103": np.eye(3),
    "openxr": _OPENXR,
    "steamvr": _OPENXR,
    "unity": np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
}
CONVENTIONS: Final = tuple(BASES)


class ConventionError(DsposerError, ValueError):
    """An unknown convention name."""


def basis(convention: str) -> np.ndarray:
    """C (3, 3): source coordinates -> REP 103."""
    try:
        return BASES[convention.strip().lower()]
    except KeyError:
        raise ConventionError(
            f"unknown convention {convention!r}; expected one of {', '.join(CONVENTIONS)}"
        ) from None


def to_rep103(
    position: np.ndarray, quat_xyzw: np.ndarray | None, convention: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """Positions (..., 3) and orientations (..., 4) xyzw of ``convention`` -> REP 103."""
    c = basis(convention)
    pos = np.asarray(position, dtype=np.float64) @ c.T
    if quat_xyzw is None:
        return pos, None
    rot = c @ quat_to_matrix(np.asarray(quat_xyzw, dtype=np.float64)) @ c.T
    return pos, matrix_to_quat(rot)


def from_rep103(
    position: np.ndarray, quat_xyzw: np.ndarray | None, convention: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """The inverse of to_rep103: REP 103 -> ``convention`` (tests synthesise driver streams)."""
    c = basis(convention)
    pos = np.asarray(position, dtype=np.float64) @ c
    if quat_xyzw is None:
        return pos, None
    rot = c.T @ quat_to_matrix(np.asarray(quat_xyzw, dtype=np.float64)) @ c
    return pos, matrix_to_quat(rot)
