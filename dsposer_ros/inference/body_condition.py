"""What the body generator is conditioned on: the head signal and the imputed hands with their
uncertainty, per frame, in the body's canonical frame (numpy only; training, evaluation and the
node all build it here, so they cannot disagree).

Per frame the condition vector has COND_DIM = 62 values:
    head     (0:18)   head features (inference.hand_window layout) in the canonical frame
    hands    (18:36)  left then right hand, 9 values each: position (m, canonical frame) and the
                      wrist's 6D rotation; what the guidance mode makes of the imputed mean
    present  (36:54)  1 where the matching hand value is given, 0 where it was dropped (dropout
                      guidance) or does not exist (position-only hands have no rotation)
    spread   (54:62)  per hand: log variance of x, y, z (canonical axes) and the log of the mean
                      rotation variance; 0 unless the mode is the distribution embedding

The canonical frame is the body representation's (data.body_repr): axes turned by the headset's
yaw at the newest frame, origin below the headset there (height kept).

Guidance (DSPoser Sec. 3.3), applied to the imputed distribution N(mu, U) where U is the
aleatoric, epistemic or total variance:
    mean       the imputed mean, no uncertainty (the "imputed hands without uncertainty" row)
    sample     one draw from N(mu, sqrt(U)) per hand value (the paper's best)
    dropout    each value dropped with a probability that grows with its variance, normalised by
               the min / max of that dimension over the window. The paper's formula, read as
               printed, drops the *least* uncertain values; we drop the most uncertain, which is
               what its text motivates
    embedding  the mean plus log U (the paper's distribution embedding)
One network is trained with all four modes mixed, so the mode is a run-time choice.
"""

from __future__ import annotations

from typing import Final, Literal

import numpy as np

from dsposer_ros.errors import DataError
from dsposer_ros.inference.hand_window import (
    HEAD_DIM,
    CanonicalFrame,
    canonical_frame,
    canonicalise_hands,
    canonicalise_head,
)

Guidance = Literal["mean", "sample", "dropout", "embedding"]
Uncertainty = Literal["aleatoric", "epistemic", "total"]
GUIDANCE_MODES: Final = ("mean", "sample", "dropout", "embedding")
UNCERTAINTY_TYPES: Final = ("aleatoric", "epistemic", "total")

HAND_VALUES: Final = 9
SPREAD_VALUES: Final = 4
COND_DIM: Final = HEAD_DIM + 2 * HAND_VALUES * 2 + 2 * SPREAD_VALUES
HANDS: Final = slice(HEAD_DIM, HEAD_DIM + 2 * HAND_VALUES)
PRESENT: Final = slice(HANDS.stop, HANDS.stop + 2 * HAND_VALUES)
SPREAD: Final = slice(PRESENT.stop, COND_DIM)
_LOG_VAR_FLOOR: Final = 1e-6  # m^2: (1 mm)^2, below any variance the imputer reports


def select_variance(
    aleatoric: np.ndarray, epistemic: np.ndarray, kind: Uncertainty = "aleatoric"
) -> np.ndarray:
    """The variance U of one uncertainty type (DSPoser Eq. 9-11)."""
    if kind == "aleatoric":
        return aleatoric
    if kind == "epistemic":
        return epistemic
    if kind == "total":
        return aleatoric + epistemic
    raise DataError(f"uncertainty must be one of {UNCERTAINTY_TYPES}, got {kind!r}")


def _check(head: np.ndarray, mean: np.ndarray, variance: np.ndarray) -> None:
    if head.shape[-1] != HEAD_DIM:
        raise DataError(f"head features must have {HEAD_DIM} values, got shape {head.shape}")
    if mean.shape[-2:] not in ((2, 9), (2, 3)) or mean.shape[:-2] != head.shape[:-1]:
        raise DataError(
            f"hands must be (..., T, 2, 9) or (..., T, 2, 3) matching head {head.shape}; "
            f"got {mean.shape}"
        )
    if variance.shape != mean.shape:
        raise DataError(f"variance {variance.shape} does not match the mean {mean.shape}")


def dropout_keep(variance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Keep mask (..., T, 2, D): drop probability = variance normalised over the window (T)."""
    lo = variance.min(axis=-3, keepdims=True)
    span = variance.max(axis=-3, keepdims=True) - lo
    p_drop = np.where(span > 0, (variance - lo) / np.where(span > 0, span, 1.0), 0.0)
    return rng.uniform(size=variance.shape) >= p_drop


def guided_hands(
    mean: np.ndarray,
    variance: np.ndarray,
    guidance: Guidance,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame hand values and keep mask (..., T, 2, D) that a guidance mode gives."""
    keep = np.ones(mean.shape, dtype=bool)
    if guidance in ("mean", "embedding"):
        return mean, keep
    if guidance == "sample":
        return mean + np.sqrt(np.maximum(variance, 0.0)) * rng.standard_normal(mean.shape), keep
    if guidance == "dropout":
        keep = dropout_keep(variance, rng)
        return np.where(keep, mean, 0.0), keep
    raise DataError(f"guidance must be one of {GUIDANCE_MODES}, got {guidance!r}")


def _canonical_variance(variance: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Diagonal position variances (..., T, 2, 3) turned into the canonical axes."""
    c2, s2 = np.cos(yaw) ** 2, np.sin(yaw) ** 2
    c2, s2 = c2[..., None, None], s2[..., None, None]
    vx, vy = variance[..., 0], variance[..., 1]
    return np.stack([c2 * vx + s2 * vy, s2 * vx + c2 * vy, variance[..., 2]], axis=-1)


def condition_features(
    head: np.ndarray,
    mean: np.ndarray,
    variance: np.ndarray,
    guidance: Guidance = "sample",
    rng: np.random.Generator | None = None,
    frame: CanonicalFrame | None = None,
) -> np.ndarray:
    """Condition vectors (..., T, COND_DIM) float32 from world-frame windows.

    head (..., T, 18); mean, variance (..., T, 2, D) with D = 9 (position + 6D rotation) or 3
    (position only), as the imputer publishes them; the variance is the chosen uncertainty type
    (select_variance). frame: the windows' canonical frame (default: the body's, from the head).
    """
    head = np.asarray(head, dtype=np.float64)
    mean = np.asarray(mean, dtype=np.float64)
    variance = np.asarray(variance, dtype=np.float64)
    _check(head, mean, variance)
    rng = rng if rng is not None else np.random.default_rng()
    frame = frame if frame is not None else canonical_frame(head)
    values, keep = guided_hands(mean, variance, guidance, rng)
    d = mean.shape[-1]
    hands = np.zeros((*mean.shape[:-1], HAND_VALUES))
    present = np.zeros(hands.shape)
    hands[..., :d] = canonicalise_hands(values, frame)
    present[..., :d] = keep
    hands = np.where(present > 0, hands, 0.0)
    spread = np.zeros((*mean.shape[:-1], SPREAD_VALUES))
    if guidance == "embedding":
        pos_var = _canonical_variance(variance[..., :3], frame.yaw_rad)
        spread[..., :3] = np.log(np.maximum(pos_var, _LOG_VAR_FLOOR))
        if d == HAND_VALUES:
            rot_var = variance[..., 3:].mean(axis=-1)
            spread[..., 3] = np.log(np.maximum(rot_var, _LOG_VAR_FLOOR))
    lead = head.shape[:-1]
    out = np.concatenate(
        [
            canonicalise_head(head, frame),
            hands.reshape(*lead, -1),
            present.reshape(*lead, -1),
            spread.reshape(*lead, -1),
        ],
        axis=-1,
    )
    return out.astype(np.float32)


def dense_condition(head: np.ndarray, hands: np.ndarray) -> np.ndarray:
    """Conditions from hands known on every frame (ground truth: the upper-bound row)."""
    hands = np.asarray(hands, dtype=np.float64)
    return condition_features(head, hands, np.zeros_like(hands), "mean")


def head_only_condition(head: np.ndarray, hand_dimensions: int = HAND_VALUES) -> np.ndarray:
    """Conditions with no hand at all (every present flag 0): the head-only row."""
    shape = (*np.shape(head)[:-1], 2, hand_dimensions)
    cond = condition_features(head, np.zeros(shape), np.zeros(shape), "mean")
    cond[..., HANDS] = 0.0
    cond[..., PRESENT] = 0.0
    return cond
