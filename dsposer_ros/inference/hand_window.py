"""Window canonicalisation for the hand imputer, shared by training and inference (numpy only).

A window is expressed in a *canonical frame* anchored at the head's pose in its newest frame:
origin = head position at the anchor frame (x, y and, optionally, z), axes = world axes rotated
about z by the head's yaw at that frame. The imputer therefore never sees where the wearer stands
or which way they face. Then every feature is normalised by training-set mean/std.

Feature layouts (see docs/architecture.md):
    head (..., T, 18): [6D rot (0:6), 6D rot velocity (6:12), position m (12:15), velocity m/frame
    (15:18)]; hands (..., T, 2, D): D = 9 [position m (0:3), 6D rot (3:9)] or D = 3 [position m].
6D rotation = first two columns of R, column-wise (r11, r21, r31, r12, r22, r32).

Under a world rotation A (here A = Rz(-yaw)) and translation: positions p -> A (p - o); velocities
and each 6D column -> A v; the rotational velocity R_{t-1}^T R_t is unchanged, because
(A R_{t-1})^T (A R_t) = R_{t-1}^T R_t.

Variances (diagonal, per dimension) map back to the world frame as the diagonal of
R diag(v) R^T for each 3-vector block (R = Rz(yaw)): var_x = c^2 v_x + s^2 v_y,
var_y = s^2 v_x + c^2 v_y, var_z = v_z. This diagonal is exact; the x-y covariance that the
rotation creates, c s (v_x - v_y), is dropped because the message carries diagonals only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.errors import DataError

HEAD_DIM = 18
HEAD_ROT6D = slice(0, 6)
HEAD_ROTVEL6D = slice(6, 12)
HEAD_POSITION = slice(12, 15)
HEAD_VELOCITY = slice(15, 18)

HAND_REPRESENTATIONS: dict[str, int] = {"position_rot6d": 9, "position": 3}
HAND_DIMENSION_NAMES: dict[str, tuple[str, ...]] = {
    "position_rot6d": ("x", "y", "z", "r11", "r21", "r31", "r12", "r22", "r32"),
    "position": ("x", "y", "z"),
}


@dataclass(frozen=True)
class CanonicalFrame:
    """Canonical frame of one or more windows: p_canon = Rz(-yaw) (p_world - origin).

    origin_m: (..., 3) world position of the canonical origin (metres).
    yaw_rad: (...,) heading of the canonical x axis in the world frame (radians).
    """

    origin_m: np.ndarray
    yaw_rad: np.ndarray


@dataclass(frozen=True)
class Normalisation:
    """Per-dimension mean/std of canonicalised training features."""

    head_mean: np.ndarray  # (18,)
    head_std: np.ndarray  # (18,)
    hand_mean: np.ndarray  # (D,)
    hand_std: np.ndarray  # (D,)

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [float(x) for x in getattr(self, k)] for k in
                ("head_mean", "head_std", "hand_mean", "hand_std")}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Normalisation:
        try:
            arrays = {k: np.asarray(d[k], dtype=np.float64) for k in
                      ("head_mean", "head_std", "hand_mean", "hand_std")}
        except KeyError as err:
            raise DataError(f"normalisation is missing {err}") from err
        return cls(**arrays)


def hand_dim(hand_repr: str) -> int:
    """Dimension D of one hand's vector for a representation name."""
    try:
        return HAND_REPRESENTATIONS[hand_repr]
    except KeyError as err:
        raise DataError(f"unknown hand representation {hand_repr!r}; "
                        f"expected one of {sorted(HAND_REPRESENTATIONS)}") from err


def _rotate_z(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate 3-vectors v (..., 3) by Rz(yaw); yaw broadcasts against v[..., 0]."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, v[..., 2]], axis=-1)


def _rotate_z_variance(var: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Diagonal of Rz(yaw) diag(var) Rz(yaw)^T for diagonal variances var (..., 3)."""
    c2, s2 = np.cos(yaw) ** 2, np.sin(yaw) ** 2
    vx, vy = var[..., 0], var[..., 1]
    return np.stack([c2 * vx + s2 * vy, s2 * vx + c2 * vy, var[..., 2]], axis=-1)


def canonical_frame(head: np.ndarray, forward_axis: int = 0, subtract_z: bool = False,
                    anchor: int = -1) -> CanonicalFrame:
    """Canonical frame of head windows (..., T, 18) from the head pose at frame `anchor`.

    forward_axis: which column of the head rotation points forward (0 = x, REP 103). Its
    horizontal projection gives the yaw; any fixed column satisfies yaw(Rz(a) R) = yaw(R) + a,
    so the result is exactly invariant to the wearer's heading.
    """
    if head.shape[-1] != HEAD_DIM:
        raise DataError(f"head features must have {HEAD_DIM} dims, got shape {head.shape}")
    if forward_axis not in (0, 1):
        raise DataError("forward_axis must be 0 or 1 (columns stored in the 6D rotation)")
    rot6d = head[..., anchor, HEAD_ROT6D]
    col = rot6d[..., 3 * forward_axis: 3 * forward_axis + 3]
    yaw = np.arctan2(col[..., 1], col[..., 0])
    origin = head[..., anchor, HEAD_POSITION].copy()
    if not subtract_z:
        origin[..., 2] = 0.0
    return CanonicalFrame(origin_m=origin, yaw_rad=yaw)


def canonicalise_head(head: np.ndarray, frame: CanonicalFrame) -> np.ndarray:
    """Head features (..., T, 18) in the world frame -> canonical frame."""
    yaw = -frame.yaw_rad[..., None]  # (..., 1) broadcasts over T
    out = head.astype(np.float64, copy=True)
    out[..., 0:3] = _rotate_z(head[..., 0:3], yaw)
    out[..., 3:6] = _rotate_z(head[..., 3:6], yaw)
    out[..., HEAD_POSITION] = _rotate_z(head[..., HEAD_POSITION] - frame.origin_m[..., None, :],
                                        yaw)
    out[..., HEAD_VELOCITY] = _rotate_z(head[..., HEAD_VELOCITY], yaw)
    return out


def canonicalise_hands(hands: np.ndarray, frame: CanonicalFrame) -> np.ndarray:
    """Hands (..., T, 2, D) in the world frame -> canonical frame (D = 9 or 3)."""
    yaw = -frame.yaw_rad[..., None, None]  # (..., 1, 1) broadcasts over T and hand
    out = hands.astype(np.float64, copy=True)
    out[..., 0:3] = _rotate_z(hands[..., 0:3] - frame.origin_m[..., None, None, :], yaw)
    if hands.shape[-1] == 9:
        out[..., 3:6] = _rotate_z(hands[..., 3:6], yaw)
        out[..., 6:9] = _rotate_z(hands[..., 6:9], yaw)
    return out


def decanonicalise_hands(hands: np.ndarray, frame: CanonicalFrame) -> np.ndarray:
    """Inverse of canonicalise_hands: canonical (..., T, 2, D) -> world frame."""
    yaw = frame.yaw_rad[..., None, None]
    out = hands.astype(np.float64, copy=True)
    out[..., 0:3] = _rotate_z(hands[..., 0:3], yaw) + frame.origin_m[..., None, None, :]
    if hands.shape[-1] == 9:
        out[..., 3:6] = _rotate_z(hands[..., 3:6], yaw)
        out[..., 6:9] = _rotate_z(hands[..., 6:9], yaw)
    return out


def decanonicalise_hand_variance(var: np.ndarray, frame: CanonicalFrame) -> np.ndarray:
    """Diagonal variances (..., T, 2, D) in the canonical frame -> diagonal in the world frame."""
    yaw = frame.yaw_rad[..., None, None]
    out = var.astype(np.float64, copy=True)
    out[..., 0:3] = _rotate_z_variance(var[..., 0:3], yaw)
    if var.shape[-1] == 9:
        out[..., 3:6] = _rotate_z_variance(var[..., 3:6], yaw)
        out[..., 6:9] = _rotate_z_variance(var[..., 6:9], yaw)
    return out


def compute_normalisation(head_canon: np.ndarray, hands_canon: np.ndarray,
                          min_std: float = 1e-3) -> Normalisation:
    """Mean/std over all windows and frames of canonicalised features (both hands pooled)."""
    h = head_canon.reshape(-1, head_canon.shape[-1])
    g = hands_canon.reshape(-1, hands_canon.shape[-1])
    return Normalisation(head_mean=h.mean(0), head_std=np.maximum(h.std(0), min_std),
                         hand_mean=g.mean(0), hand_std=np.maximum(g.std(0), min_std))


def pad_window(head: np.ndarray, hands: np.ndarray, visible: np.ndarray, length: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Pad a window shorter than `length` at the front by repeating its first frame.

    Padded hand frames are marked invisible, so they never reach the encoder. Returns the padded
    (head, hands, visible) and the number of padded frames (slice [n_pad:] recovers the input).
    Windows longer than `length` are an error: the caller decides which frames to keep.
    """
    t = head.shape[0]
    if t > length:
        raise DataError(f"window has {t} frames, more than the model's {length}")
    if t == 0:
        raise DataError("window is empty")
    n_pad = length - t
    if n_pad == 0:
        return head, hands, visible, 0
    head_p = np.concatenate([np.repeat(head[:1], n_pad, 0), head], 0)
    hands_p = np.concatenate([np.repeat(hands[:1], n_pad, 0), hands], 0)
    vis_p = np.concatenate([np.zeros((n_pad, 2), dtype=bool), visible], 0)
    return head_p, hands_p, vis_p, n_pad


@dataclass(frozen=True)
class CanonicalisationConfig:
    """How windows are anchored; stored with the model so training and inference agree."""

    forward_axis: int = 0  # column of the head rotation that points forward
    subtract_z: bool = False  # also subtract the head's height (keep False: height is informative)

    def to_dict(self) -> dict[str, int | bool]:
        return {"forward_axis": self.forward_axis, "subtract_z": self.subtract_z}


def prepare_model_inputs(head: np.ndarray, hands: np.ndarray, visible: np.ndarray,
                         norm: Normalisation, canon: CanonicalisationConfig
                         ) -> tuple[np.ndarray, np.ndarray, CanonicalFrame]:
    """World-frame windows -> normalised canonical float32 model inputs.

    head (..., T, 18), hands (..., T, 2, D), visible (..., T, 2). Invisible hand entries are set
    to zero (the training mean) so that whatever the caller stored there - stale values, zeros,
    NaN - never reaches the model; the model's attention mask blocks them as well.
    Returns head_n (..., T, 18), hands_n (..., T, 2, D) and the canonical frame.
    """
    frame = canonical_frame(head, canon.forward_axis, canon.subtract_z)
    safe_hands = np.where(visible[..., None], hands, 0.0)
    head_n = (canonicalise_head(head, frame) - norm.head_mean) / norm.head_std
    hands_n = (canonicalise_hands(safe_hands, frame) - norm.hand_mean) / norm.hand_std
    hands_n = np.where(visible[..., None], hands_n, 0.0)
    return head_n.astype(np.float32), hands_n.astype(np.float32), frame


def restore_outputs(member_mean: np.ndarray, member_var: np.ndarray, norm: Normalisation,
                    frame: CanonicalFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Member outputs (M, ..., T, 2, D) in normalised canonical units -> world-frame ensemble.

    Each member's mean is mapped to the world frame first, so the epistemic variance (population
    variance over members, DSPoser Eq. 5) is computed exactly in world axes; the aleatoric
    variance (mean of member variances, Eq. 4) is rotated as a diagonal (see module docstring).
    Returns mean, aleatoric, epistemic: (..., T, 2, D) in world units (m, m^2 for positions).
    """
    means_w = decanonicalise_hands(member_mean * norm.hand_std + norm.hand_mean, frame)
    mean = means_w.mean(0)
    epistemic = ((means_w - mean) ** 2).mean(0)
    aleatoric = decanonicalise_hand_variance(member_var.mean(0) * norm.hand_std**2, frame)
    return mean, aleatoric, epistemic
