"""Precision-weighted blend of the imputer's mean with interpolation between observations.

The residual imputer starts from interpolation next to what it saw, but on motions unlike its
training data its residual can do worse than interpolation alone (unseen content at 70 % visible:
9.9 vs 6.0 cm). Interpolation's own error is predictable from the gap's geometry (frames to the
nearest observation, length of the gap, how fast the hand moved where it was last and next seen)
and is measured once on validation windows; the model's
error is what its variance says, and that variance grows where its members disagree, which is
where the motion is unlike what they were trained on. So on every invisible frame of a hand that
was seen somewhere in the window the two estimates are combined by their variances:

    w = k v_interp / (k v_interp + v_model),   mean = w model + (1 - w) interpolation

with one strength k chosen on validation (evaluation.blend_fit). Where the blend has an
observation check (check_prior_runs, inference.observation_check), each window's own hidden
observations scale v_model and v_interp first. v_model is the raw (unscaled)
total variance averaged over the position coordinates, so refitting the variance scale does not
move the mean. One weight per frame and hand applies to every dimension of the hand vector (the
interpolated 6D rotation too). Observed frames and hands never seen in the window are unchanged.
numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.inference.hand_prior import observation_neighbours

MAX_NEAREST = 40  # frames; farther gaps share the last row
MAX_SPAN = 41  # frames between the two observations; 0 = observed on one side only
POS = slice(0, 3)
# Hand speed at the gap's edges (m per model frame, 30 fps: 0.15-1.2 m/s): where visibility
# follows the motion (a hand leaving the camera's view moves), the gap's geometry alone
# under-states interpolation's error. Buckets: below each edge, above the last, and unknown
# (no two consecutive observations at either edge).
SPEED_EDGES_M = (0.005, 0.01, 0.02, 0.04)


def gap_geometry(visible: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame and hand of visible (..., T, 2): frames to the nearest observation (0 on observed
    frames), the gap's length between its two observations (0 where there is one on one side
    only), both clipped to the table, and whether the hand was seen anywhere in the window."""
    prev, nxt = observation_neighbours(visible)
    idx = np.arange(visible.shape[-2])[:, None]
    big = 10 * (MAX_SPAN + 1)
    d_prev = np.where(prev >= 0, idx - prev, big)
    d_next = np.where(nxt >= 0, nxt - idx, big)
    nearest = np.clip(np.minimum(d_prev, d_next), 0, MAX_NEAREST)
    both = (prev >= 0) & (nxt >= 0)
    span = np.where(both, np.clip(d_prev + d_next, 0, MAX_SPAN), 0)
    return nearest, span, (prev >= 0) | (nxt >= 0)


def edge_speed_bucket(hands: np.ndarray, visible: np.ndarray,
                      edges: tuple[float, ...] = SPEED_EDGES_M) -> np.ndarray:
    """Speed bucket (..., T, 2) of each frame's gap: the faster of the hand's speeds at the
    observation before and the one after (each from its step to a neighbouring observed frame),
    bucketed by edges; len(edges) + 1 where neither edge has a speed. hands (..., T, 2, D)
    (positions first; values of invisible frames ignored), visible (..., T, 2)."""
    pos = np.where(visible[..., None], hands[..., POS], 0.0)
    step = np.linalg.norm(np.diff(pos, axis=-3), axis=-1)  # (..., T-1, 2)
    step = np.where(visible[..., 1:, :] & visible[..., :-1, :], step, -1.0)
    pad = np.full(visible[..., :1, :].shape, -1.0)
    at_obs = np.maximum(np.concatenate([pad, step], -2), np.concatenate([step, pad], -2))
    prev, nxt = observation_neighbours(visible)
    before = np.where(prev >= 0, np.take_along_axis(at_obs, np.maximum(prev, 0), -2), -1.0)
    after = np.where(nxt >= 0, np.take_along_axis(at_obs, np.maximum(nxt, 0), -2), -1.0)
    speed = np.maximum(before, after)
    return np.where(speed >= 0, np.digitize(speed, edges), len(edges) + 1)


INTERPOLANTS = ("world", "head_relative")


@dataclass(frozen=True)
class InterpolationBlend:
    """Interpolation's mean squared error per position coordinate (m^2) by (speed bucket,
    nearest, span), and the strength k (see the module docstring). Without speed_edges_m the
    table has one bucket (a 2-D table is read so)."""

    variance_m2: np.ndarray  # (len(speed_edges_m) + 2 or 1, MAX_NEAREST + 1, MAX_SPAN + 1)
    strength: float
    speed_edges_m: tuple[float, ...] = ()
    check_prior_runs: float | None = None  # None: no observation check
    # the check's mean ratios on validation (model, interpolation): see observation_check
    check_expected_ratio: tuple[float, float] = (1.0, 1.0)
    # 1: the check hides the even-numbered runs; 2: also, beside them, the odd-numbered ones
    check_parities: int = 1
    # what the model is blended with: "world" (the prior: linear interpolation of world
    # positions) or "head_relative" (hand_prior.head_relative_interpolation)
    interpolant: str = "world"
    # False: the check rescales only the model's variance (interpolation's factor stays 1)
    check_interpolation: bool = True

    def __post_init__(self) -> None:
        v = np.asarray(self.variance_m2, np.float64)
        v = v[None] if v.ndim == 2 else v
        edges = tuple(float(e) for e in self.speed_edges_m)
        want = (len(edges) + 2 if edges else 1, MAX_NEAREST + 1, MAX_SPAN + 1)
        if v.shape != want or not np.isfinite(v).all() or (v < 0).any():
            raise ValueError(f"variance_m2 must be finite, >= 0, shape {want}; got {v.shape}")
        if list(edges) != sorted(edges):
            raise ValueError(f"speed_edges_m must increase, got {edges}")
        if not (np.isfinite(self.strength) and self.strength > 0):
            raise ValueError(f"strength must be > 0, got {self.strength}")
        c = self.check_prior_runs
        if c is not None and not (np.isfinite(c) and c > 0):
            raise ValueError(f"check_prior_runs must be > 0 or absent, got {c}")
        ratio = tuple(float(r) for r in self.check_expected_ratio)
        if len(ratio) != 2 or not all(np.isfinite(r) and r > 0 for r in ratio):
            raise ValueError(f"check_expected_ratio must be two numbers > 0, got {ratio}")
        if self.interpolant not in INTERPOLANTS:
            raise ValueError(f"interpolant must be one of {INTERPOLANTS}, got {self.interpolant!r}")
        if self.check_parities not in (1, 2):
            raise ValueError(f"check_parities must be 1 or 2, got {self.check_parities}")
        object.__setattr__(self, "check_expected_ratio", ratio)
        object.__setattr__(self, "variance_m2", v)
        object.__setattr__(self, "speed_edges_m", edges)

    @classmethod
    def from_dict(cls, d: dict) -> InterpolationBlend:
        check = d.get("check_prior_runs")
        return cls(np.asarray(d["variance_m2"], np.float64), float(d["strength"]),
                   tuple(d.get("speed_edges_m", ())), None if check is None else float(check),
                   tuple(d.get("check_expected_ratio", (1.0, 1.0))),
                   int(d.get("check_parities", 1)), str(d.get("interpolant", "world")),
                   bool(d.get("check_interpolation", True)))

    def to_dict(self) -> dict:
        return {"variance_m2": self.variance_m2.round(8).tolist(), "strength": self.strength,
                "speed_edges_m": list(self.speed_edges_m),
                "check_prior_runs": self.check_prior_runs,
                "check_expected_ratio": list(self.check_expected_ratio),
                "check_parities": self.check_parities, "interpolant": self.interpolant,
                "check_interpolation": self.check_interpolation}

    def interpolation_variance(self, visible: np.ndarray,
                               hands: np.ndarray | None = None) -> np.ndarray:
        """k v_interp (..., T, 2): the table's variance per position coordinate times the
        strength, for the gaps of visible (hands: the observations, where the table has speed
        buckets)."""
        nearest, span, _ = gap_geometry(visible)
        if self.speed_edges_m:
            if hands is None:
                raise ValueError("this blend's table has speed buckets: pass the hands")
            bucket = edge_speed_bucket(hands, visible, self.speed_edges_m)
        else:
            bucket = np.zeros_like(nearest)
        return self.strength * self.variance_m2[bucket, nearest, span]

    def model_weight(self, visible: np.ndarray, model_var: np.ndarray,
                     hands: np.ndarray | None = None,
                     scales: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """w (..., T, 2) in [0, 1]; 1 on observed frames and for hands not seen in the window.
        model_var (..., T, 2, D): raw total variance, positions first; hands (..., T, 2, D): the
        observations (needed where the table has speed buckets); scales: the observation
        check's factors (..., 2) for the model's and interpolation's variances."""
        anchored = gap_geometry(visible)[2]
        v_interp = self.interpolation_variance(visible, hands)
        v_model = np.maximum(model_var[..., POS].mean(-1), 1e-12)
        if scales is not None:
            v_model = v_model * scales[0][..., None, :]
            v_interp = v_interp * scales[1][..., None, :]
        w = v_interp / (v_interp + v_model)
        return np.where(anchored & ~visible, w, 1.0)

    def apply(self, mean: np.ndarray, interpolated: np.ndarray, visible: np.ndarray,
              model_var: np.ndarray, hands: np.ndarray | None = None,
              scales: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The blended mean (..., T, 2, D) from the model's mean, the interpolation (the prior,
        same layout), the model's raw total variance, the observations and the observation
        check's scales (where there was one)."""
        w = self.model_weight(visible, model_var, hands, scales)[..., None]
        return w * mean + (1.0 - w) * interpolated


def fit_interpolation_variance(nearest: np.ndarray, span: np.ndarray, sq_error: np.ndarray,
                               min_count: int = 20) -> np.ndarray:
    """Table of mean squared error per coordinate from samples (invisible anchored frames).

    A cell with fewer than min_count samples takes the mean of its row (same distance to the
    nearest observation, any span); an empty row takes the row before it (the first non-empty
    row above for row 0), so the table never has holes."""
    shape = (MAX_NEAREST + 1, MAX_SPAN + 1)
    total, count = np.zeros(shape), np.zeros(shape)
    np.add.at(total, (nearest, span), sq_error)
    np.add.at(count, (nearest, span), 1)
    if not count.any():
        raise ValueError("no samples to fit the interpolation variance on")
    table = np.where(count >= min_count, total / np.maximum(count, 1), np.nan)
    rows = total.sum(1) / np.maximum(count.sum(1), 1)
    has_row = count.sum(1) > 0
    for d in range(shape[0]):
        fill = rows[d] if has_row[d] else np.nan
        table[d] = np.where(np.isnan(table[d]), fill, table[d])
    filled = [d for d in range(shape[0]) if has_row[d]]
    for d in range(shape[0]):
        if not has_row[d]:
            earlier = [r for r in filled if r < d]
            table[d] = table[earlier[-1] if earlier else filled[0]]
    return table


def fit_speed_tables(nearest: np.ndarray, span: np.ndarray, bucket: np.ndarray,
                     sq_error: np.ndarray, n_buckets: int, min_count: int = 20,
                     min_bucket: int = 500) -> np.ndarray:
    """(n_buckets, ...) tables, one per speed bucket (fit_interpolation_variance on its samples);
    a bucket with fewer than min_bucket samples takes the table of all samples."""
    pooled = fit_interpolation_variance(nearest, span, sq_error, min_count)
    tables = []
    for b in range(n_buckets):
        m = bucket == b
        tables.append(fit_interpolation_variance(nearest[m], span[m], sq_error[m], min_count)
                      if m.sum() >= min_bucket else pooled)
    return np.stack(tables)
