"""Full-body metrics (numpy only), as AGRoL / AvatarPoser / HMD-Poser define them
(../shared/notes/field.md), with 95% confidence intervals.

Inputs are N windows (or sequences) of T frames: positions (N, T, 22, 3) in metres, global joint
rotations (N, T, 22, 3, 3), both in the same world frame; fps is the frame rate. Each per-window
function returns (N,) values, the mean over that window's frames and joints:

- MPJPE (cm): mean Euclidean joint position error.
- MPJVE (cm/s): velocities as per-frame differences times fps, then the Euclidean error.
- MPJRE (deg): local rotations (R_parent^T R_j) of joints 1..21 (root excluded) as axis-angle
  vectors; the mean absolute component-wise difference, each wrapped to [-pi, pi] (AGRoL).
  ``mpjre_geodesic_deg`` is the rotation-angle alternative on global rotations of all joints.
- Jitter (10^2 m/s^3): mean norm of the third difference of positions times fps^3.
- Hand PE = wrists, Upper PE = skeleton.UPPER_BODY, Lower PE = skeleton.LOWER_BODY (cm).

Summaries (``summarise``): a row's value is the mean over *groups* (takes) of each group's mean
over its windows, as AGRoL averages per sequence, and the 95% interval is +-1.96 standard errors of
those group means. Windows of one take overlap and share the actor's motion, so they are not
independent; takes are the unit that is. Without groups every window counts as its own group.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.geometry import matrix_to_axis_angle, rotation_angle

CM_PER_M: Final = 100.0
DEG_PER_RAD: Final = 180.0 / np.pi
JITTER_UNIT_M_S3: Final = 100.0  # jitter is reported in 10^2 m/s^3
Z_95: Final = 1.959963984540054  # two-sided 95% quantile of the normal distribution
ROW_KEYS: Final = (
    "mpjpe_cm",
    "mpjve_cm_s",
    "mpjre_deg",
    "jitter",
    "hand_pe_cm",
    "upper_pe_cm",
    "lower_pe_cm",
)
_PARENTS: Final = skeleton.parents_array()


def _per_window(x: np.ndarray) -> np.ndarray:
    """Mean over every axis but the first: (N, ...) -> (N,)."""
    return x.reshape(x.shape[0], -1).mean(axis=1)


def joint_position_error_cm(
    pred_m: np.ndarray, true_m: np.ndarray, joints: Sequence[int] | None = None
) -> np.ndarray:
    """Mean joint position error per window (cm): (N, T, J, 3) -> (N,), over ``joints`` if given."""
    d = np.linalg.norm(np.asarray(pred_m, np.float64) - true_m, axis=-1)  # (N, T, J)
    if joints is not None:
        d = d[..., list(joints)]
    return CM_PER_M * _per_window(d)


def mpjpe_cm(pred_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    return joint_position_error_cm(pred_m, true_m)


def hand_pe_cm(pred_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    return joint_position_error_cm(pred_m, true_m, skeleton.WRISTS)


def upper_pe_cm(pred_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    return joint_position_error_cm(pred_m, true_m, skeleton.UPPER_BODY)


def lower_pe_cm(pred_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    return joint_position_error_cm(pred_m, true_m, skeleton.LOWER_BODY)


def mpjve_cm_s(pred_m: np.ndarray, true_m: np.ndarray, fps: float) -> np.ndarray:
    """Mean joint velocity error per window (cm/s): (N, T, J, 3) -> (N,); needs T >= 2."""
    dv = np.diff(np.asarray(pred_m, np.float64) - true_m, axis=1) * fps
    return CM_PER_M * _per_window(np.linalg.norm(dv, axis=-1))


def jitter(pos_m: np.ndarray, fps: float) -> np.ndarray:
    """Mean third-derivative magnitude per window (10^2 m/s^3): (N, T, J, 3) -> (N,); T >= 4."""
    p = np.asarray(pos_m, np.float64)
    third = p[:, 3:] - 3 * p[:, 2:-1] + 3 * p[:, 1:-2] - p[:, :-3]
    return _per_window(np.linalg.norm(third, axis=-1)) * fps**3 / JITTER_UNIT_M_S3


def local_axis_angle(global_rot: np.ndarray) -> np.ndarray:
    """Local rotations of joints 1..21 as axis-angle vectors: (..., 22, 3, 3) -> (..., 21, 3)."""
    r = np.asarray(global_rot, np.float64)
    local = np.swapaxes(r[..., _PARENTS[1:], :, :], -1, -2) @ r[..., 1:, :, :]
    return matrix_to_axis_angle(local)


def mpjre_deg(pred_rot: np.ndarray, true_rot: np.ndarray) -> np.ndarray:
    """AGRoL's MPJRE per window (deg): global rotations (N, T, 22, 3, 3) -> (N,)."""
    diff = local_axis_angle(true_rot) - local_axis_angle(pred_rot)
    diff = (diff + np.pi) % (2 * np.pi) - np.pi
    return DEG_PER_RAD * _per_window(np.abs(diff))


def mpjre_geodesic_deg(pred_rot: np.ndarray, true_rot: np.ndarray) -> np.ndarray:
    """Mean rotation angle of R_pred^T R_true over all joints per window (deg)."""
    rel = np.swapaxes(np.asarray(pred_rot, np.float64), -1, -2) @ true_rot
    return DEG_PER_RAD * _per_window(rotation_angle(rel))


def mean_ci95(values: np.ndarray, groups: np.ndarray | None = None) -> tuple[float, float]:
    """(mean of group means, 95% half-width over groups); see the module docstring.

    values (N,); groups (N,) labels or None (each value its own group). NaN for no values; the
    half-width is NaN with fewer than two groups.
    """
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return float("nan"), float("nan")
    if groups is None:
        means = v
    else:
        _, inverse = np.unique(np.asarray(groups), return_inverse=True)
        means = np.bincount(inverse, weights=v) / np.bincount(inverse)
    if means.size < 2:
        return float(means.mean()), float("nan")
    half = Z_95 * means.std(ddof=1) / np.sqrt(means.size)
    return float(means.mean()), float(half)


def window_metrics(
    pred_pos_m: np.ndarray,
    true_pos_m: np.ndarray,
    pred_rot: np.ndarray,
    true_rot: np.ndarray,
    fps: float,
) -> dict[str, np.ndarray]:
    """Every per-window metric (N,) of a table row, plus ``jitter_gt`` and the geodesic MPJRE."""
    position: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
        "mpjpe_cm": mpjpe_cm,
        "hand_pe_cm": hand_pe_cm,
        "upper_pe_cm": upper_pe_cm,
        "lower_pe_cm": lower_pe_cm,
    }
    out = {k: f(pred_pos_m, true_pos_m) for k, f in position.items()}
    out["mpjve_cm_s"] = mpjve_cm_s(pred_pos_m, true_pos_m, fps)
    out["mpjre_deg"] = mpjre_deg(pred_rot, true_rot)
    out["mpjre_geodesic_deg"] = mpjre_geodesic_deg(pred_rot, true_rot)
    out["jitter"] = jitter(pred_pos_m, fps)
    out["jitter_gt"] = jitter(true_pos_m, fps)
    return out


def summarise(per_window: dict[str, np.ndarray], groups: np.ndarray | None = None) -> dict:
    """One table row: each metric's mean over groups and ``<key>_ci95`` half-width, plus counts
    and ``mpjpe_cm_window_mean`` (every window weighted alike)."""
    row: dict[str, float | int] = {}
    for key, values in per_window.items():
        mean, half = mean_ci95(values, groups)
        row[key] = mean
        row[f"{key}_ci95"] = half
    if "mpjpe_cm" in per_window:  # the plain window mean, for comparison with training logs
        row["mpjpe_cm_window_mean"] = float(np.mean(per_window["mpjpe_cm"]))
    n = len(next(iter(per_window.values()))) if per_window else 0
    row["windows"] = int(n)
    row["groups"] = int(np.unique(groups).size) if groups is not None else int(n)
    return row
