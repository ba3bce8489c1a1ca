"""Per-subset, per-visibility-regime evaluation of a hand imputer (numpy + onnxruntime).

Subsets (dsposer_ros.data.windows splits; none is seen in training):
    test-dataset-1, test-dataset-2  the test split of each Bandai dataset
    heldout                         the held-out styles (elderly / old)
    unseen_content                  leave-content-out: dance and fighting never seen in training
Regimes (signals.visibility_regimes): cone90 (the paper's 90 deg cone), camera (the egocentric
bag's 35 deg pitched camera rectangle), random10 / 35 / 50 / 70 (random visible spans with that
expected share of frames, seeded).

Each cell: invisible-frame position error (cm) of the model, linear interpolation, hold-last,
the head-relative mean, linear interpolation of the hands relative to the head (in its yaw frame)
and the head-only regressor (a learned model without hand input); the same for the invisible
frames next to an observation (at most NEAR_FRAMES away) for the model and both interpolations;
the observed-frame error (median, p99, max); +-1 / 2 sigma coverage of the total variance on
invisible position coordinates (with the variance scale or calibration in use).
Where the model has an interpolation blend, `model` is what it publishes and
`model_without_blend` the network alone; where it has a head-regressor blend,
`model_without_head_blend` is it with the interpolation blend only; where the interpolation
blend has an observation check (inference.observation_check), `model_without_check` is the
published mean without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsposer_ros.data.bandai import source_dataset
from dsposer_ros.evaluation.metrics import position_error_cm
from dsposer_ros.geometry import matrix_to_quat, quat_to_matrix, rot6d_to_matrix
from dsposer_ros.inference.hand_prior import (
    fit_head_relative_mean,
    gap_features,
    head_relative_interpolation,
    head_relative_prior,
    hold_observations,
    interpolate_observations,
)
from dsposer_ros.inference.imputer import HandTrajectoryImputer, ImputedHands
from dsposer_ros.inference.variance_calibration import (
    VarianceCalibration,
    position_variance_key,
    scale_factor,
)
from dsposer_ros.signals.visibility_regimes import camera_mask, cone_mask, random_spans

POS = slice(0, 3)
SUBSETS = ("test-dataset-1", "test-dataset-2", "heldout", "unseen_content")
REGIMES = ("cone90", "camera", "random10", "random35", "random50", "random70")
NEAR_FRAMES = 3
# training-free; head-relative interpolation is the list plus the strongest one we found
BASELINES = ("linear_interpolation", "hold_last_value", "head_relative_mean",
             "head_relative_interpolation")
METHODS = ("model", *BASELINES, "head_only_regressor")


@dataclass
class EvalWindows:
    """Windows of one subset, world frame."""

    head: np.ndarray  # (N, T, 18)
    hands: np.ndarray  # (N, T, 2, D)
    head_pose: np.ndarray  # (N, T, 7) position + quaternion xyzw
    take: np.ndarray | None = None  # (N,) take names where known (dataset-N_...)

    def __len__(self) -> int:
        return int(self.head.shape[0])

    def select(self, idx: np.ndarray) -> EvalWindows:
        take = None if self.take is None else self.take[idx]
        return EvalWindows(self.head[idx], self.hands[idx], self.head_pose[idx], take)


def windows_from_features(head: np.ndarray, hands: np.ndarray) -> EvalWindows:
    """EvalWindows from head features alone (head_pose rebuilt from position + 6D rotation)."""
    head = np.asarray(head, np.float64)
    quat = matrix_to_quat(rot6d_to_matrix(head[..., 0:6]))
    return EvalWindows(
        head, np.asarray(hands, np.float64), np.concatenate([head[..., 12:15], quat], -1)
    )


def regime_visibility(regime: str, w: EvalWindows, seed: int = 0) -> np.ndarray:
    """Visibility (N, T, 2) of a named regime; seeded, so every method sees the same frames."""
    pos = w.head_pose[..., :3].astype(np.float64)
    rot = quat_to_matrix(w.head_pose[..., 3:].astype(np.float64))
    wrists = w.hands[..., POS].astype(np.float64)
    if regime == "cone90":
        return cone_mask(pos, rot, wrists, 90.0)
    if regime == "camera":
        return camera_mask(pos, rot, wrists)
    if regime.startswith("random"):
        share = int(regime.removeprefix("random")) / 100
        return random_spans(len(w), w.head.shape[1], share, np.random.default_rng(seed))
    raise ValueError(f"unknown regime {regime!r}; expected one of {REGIMES}")


def run_imputer(
    imp: HandTrajectoryImputer,
    head: np.ndarray,
    hands: np.ndarray,
    vis: np.ndarray,
    batch: int = 256,
    blend: bool = True,
    head_blend: bool = True,
    check: bool = True,
) -> ImputedHands:
    parts = [
        imp.impute_batch(head[i : i + batch], hands[i : i + batch], vis[i : i + batch],
                         blend=blend, head_blend=head_blend, check=check)
        for i in range(0, head.shape[0], batch)
    ]
    return ImputedHands(
        *(
            np.concatenate([getattr(p, f) for p in parts])
            for f in ("mean", "aleatoric", "epistemic", "observed")
        )
    )


@dataclass
class Baselines:
    """What the trivial and learned baselines need (fitted on the validation split)."""

    head_relative_offsets: np.ndarray  # (2, 3)
    forward_axis: int = 0
    head_only: object | None = None  # inference.head_regressor.HeadOnlyRegressor

    @classmethod
    def fit(cls, val: EvalWindows, forward_axis: int, head_only: object | None) -> Baselines:
        offsets = fit_head_relative_mean(val.head, val.hands[..., POS], forward_axis)
        return cls(offsets, forward_axis, head_only)

    def predict(self, w: EvalWindows, vis: np.ndarray) -> dict[str, np.ndarray]:
        head_rel = head_relative_prior(w.head, self.head_relative_offsets, self.forward_axis)
        obs = np.where(vis[..., None], w.hands[..., POS], 0.0)
        out = {
            "linear_interpolation": interpolate_observations(obs, vis, head_rel),
            "hold_last_value": hold_observations(obs, vis, head_rel),
            "head_relative_mean": head_rel,
            "head_relative_interpolation": head_relative_interpolation(
                w.head, w.hands[..., POS], vis, self.head_relative_offsets, self.forward_axis),
        }
        if self.head_only is not None:
            out["head_only_regressor"] = self.head_only.predict(w.head)
        return out


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def coverage(
    out: ImputedHands, truth: np.ndarray, where: np.ndarray,
    scale: float | VarianceCalibration, k: float
) -> float:
    var = scale_factor(scale, out.total) * out.total[..., POS]
    inside = np.abs(out.mean[..., POS] - truth) <= k * np.sqrt(var)
    return _mean(inside[where])


def evaluate_cell(
    imp: HandTrajectoryImputer, base: Baselines, w: EvalWindows, vis: np.ndarray,
    scale: float | VarianceCalibration
) -> dict:
    """Every metric of one (subset, regime) cell; see the module docstring."""
    truth = w.hands[..., POS]
    out = run_imputer(imp, w.head, w.hands, vis)
    preds = {"model": out.mean[..., POS], **base.predict(w, vis)}
    inv = ~vis
    gap = gap_features(vis)
    nearest = np.minimum(gap[..., 1], gap[..., 2]) * vis.shape[1]  # frames
    near = inv & (nearest <= NEAR_FRAMES)
    errs = {k: position_error_cm(p, truth) for k, p in preds.items()}
    near_methods = ["model", "linear_interpolation", "head_relative_interpolation"]
    if getattr(imp, "blend", None) is not None:  # what the blend adds (interpolation_blend)
        raw = run_imputer(imp, w.head, w.hands, vis, blend=False, head_blend=False)
        errs["model_without_blend"] = position_error_cm(raw.mean[..., POS], truth)
        near_methods.append("model_without_blend")
    if getattr(getattr(imp, "blend", None), "check_prior_runs", None) is not None:
        plain = run_imputer(imp, w.head, w.hands, vis, check=False)  # what the check adds
        errs["model_without_check"] = position_error_cm(plain.mean[..., POS], truth)
        near_methods.append("model_without_check")
    if getattr(imp, "head_blend", None) is not None:  # what the head-regressor blend adds
        mid = run_imputer(imp, w.head, w.hands, vis, head_blend=False)
        errs["model_without_head_blend"] = position_error_cm(mid.mean[..., POS], truth)
        near_methods.append("model_without_head_blend")
    obs_err = errs["model"][vis]
    trivial = min(_mean(errs[k][inv]) for k in BASELINES)
    best = min(_mean(e[inv]) for k, e in errs.items() if not k.startswith("model"))
    model = _mean(errs["model"][inv])
    return {
        "windows": len(w),
        "visible_share": float(vis.mean()),
        "invisible_frames": int(inv.sum()),
        "near_frames": int(near.sum()),
        "invisible_cm": {k: _mean(e[inv]) for k, e in errs.items()},
        "near_observation_cm": {k: _mean(errs[k][near]) for k in near_methods},
        "observed_cm": {
            "median": float(np.median(obs_err)) if obs_err.size else float("nan"),
            "p99": float(np.percentile(obs_err, 99)) if obs_err.size else float("nan"),
            "max": float(obs_err.max()) if obs_err.size else float("nan"),
            "mean": _mean(obs_err),
        },
        "coverage_1sigma": coverage(out, truth, inv, scale, 1.0),
        "coverage_2sigma": coverage(out, truth, inv, scale, 2.0),
        "model_over_linear": model / errs["linear_interpolation"][inv].mean()
        if inv.any()
        else float("nan"),
        "model_over_best_trivial": model / trivial,
        "model_over_best_baseline": model / best,
    }


def fit_variance_scale(
    imp: HandTrajectoryImputer,
    val: EvalWindows,
    regimes: tuple[str, ...],
    k: float = 2.0,
    target: float = 0.954,
) -> float:
    """One variance scale so that +-k sigma covers `target` of the invisible position coordinates
    of the validation windows, pooled over the regimes (never fitted on a test subset)."""
    zs = []
    for r in regimes:
        vis = regime_visibility(r, val, seed=1)
        out = run_imputer(imp, val.head, val.hands, vis)
        z = np.abs(out.mean[..., POS] - val.hands[..., POS]) / np.sqrt(out.total[..., POS])
        zs.append(z[~vis].ravel())
    z = np.concatenate(zs)
    return float((np.quantile(z, target) / k) ** 2) if z.size else 1.0


def _validation_z(imp: HandTrajectoryImputer, val: EvalWindows, regimes: tuple[str, ...]
                  ) -> dict[str, np.ndarray]:
    """Per invisible position coordinate of val under every regime: standardised error z,
    calibration key, window index and regime, as flat arrays (raw variances)."""
    cols: dict[str, list[np.ndarray]] = {"z": [], "key": [], "window": [], "regime": []}
    for r in regimes:
        vis = regime_visibility(r, val, seed=1)
        out = run_imputer(imp, val.head, val.hands, vis)
        z = np.abs(out.mean[..., POS] - val.hands[..., POS]) / np.sqrt(out.total[..., POS])
        m = np.broadcast_to((~vis)[..., None], z.shape)
        key = np.broadcast_to(position_variance_key(out.total), z.shape)
        win = np.broadcast_to(np.arange(len(val))[:, None, None, None], z.shape)
        for name, x in (("z", z), ("key", key), ("window", win)):
            cols[name].append(x[m])
        cols["regime"].append(np.full(int(m.sum()), r))
    return {k: np.concatenate(v) for k, v in cols.items()}


def fit_variance_calibration(
    imp: HandTrajectoryImputer, val: EvalWindows, regimes: tuple[str, ...], bins: int = 10
) -> tuple[VarianceCalibration, dict]:
    """The calibration by predicted variance (inference.variance_calibration) on the validation
    split, its source datasets weighted equally, and a report: ±2σ coverage per regime and
    dataset in a two-fold check (fitted on half the windows, scored on the other half) for it
    and for the single pooled scale. imp must publish raw variances (variance_scale 1, no
    calibration), as in evaluation.imputation.evaluate."""
    # without take names, one group
    names = val.take.astype(str) if val.take is not None else np.full(len(val), "all")
    group_of_window = np.array([source_dataset(t) for t in names])
    d = _validation_z(imp, val, regimes)
    groups = group_of_window[d["window"]]
    cal = VarianceCalibration.fit(d["z"], d["key"], groups, bins)
    half = (np.random.default_rng(0).permutation(len(val)) < len(val) // 2)[d["window"]]
    binned, single = np.empty(len(d["z"])), np.empty(len(d["z"]))
    for fold in (half, ~half):
        part = VarianceCalibration.fit(d["z"][fold], d["key"][fold], groups[fold], bins)
        binned[~fold] = part.scale_at(d["key"][~fold])
        single[~fold] = (np.quantile(d["z"][fold], 0.954) / 2) ** 2
    report: dict = {"bins": bins, "weighting": "source datasets equally",
                    # fit_variance_scale's value, from the same pass over val
                    "single_scale": float((np.quantile(d["z"], 0.954) / 2) ** 2),
                    "two_fold_coverage_2sigma": {}}
    for r in regimes:
        for g in np.unique(groups):
            sel = (d["regime"] == r) & (groups == g)
            report["two_fold_coverage_2sigma"][f"{r}/{g}"] = {
                name: float((d["z"][sel] <= 2 * np.sqrt(s[sel])).mean())
                for name, s in (("binned", binned), ("single_scale", single))}
    return cal, report
