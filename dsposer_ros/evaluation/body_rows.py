"""The rows of the body generator's evaluation table (DSPoser Table 1; the command is
evaluation/body_generation.py), numpy + onnxruntime only.

Every window (T = 40, stride 20 as the paper's T_s) of the test split goes through the code the
node runs: the committed imputer (HandTrajectoryImputer via generalisation.run_imputer) on the
hands a visibility regime shows, then load_body_generator(...).generate, whose conditions come from
inference.body_condition. Joints are placed with the head joint on the headset and scored against
the ground truth with evaluation.body_metrics (95% CI over takes). Bone offsets are the wearer's,
from the ground truth (as the VQ-VAE row and AvatarPoser / AGRoL take the subject's shape).

Rows (ROW_ORDER):
    vqvae_recon             the VQ-VAE's encode/decode of the ground-truth body
    head_only               no hand at all (the main model's generate_head_only when it has one,
                            else the regressor's: it is trained with a share of head-only windows)
    interpolated_hands      the main model on linearly interpolated observed hands, no variance
    imputed_no_uncertainty  the main model on the imputed hands, guidance "mean"
    dsposer                 the main model at its defaults
    dsposer_refined         the same, its body corrected by the body refiner (the generator's
                            `refine` option; skipped for a generator without one)
    dsposer_<g>_<u>         ablations: guidance g (sample, dropout, embedding) with variance u
    regression              the deterministic regressor at its defaults
    dense_hands             the main model on ground-truth hands on every frame (the upper bound)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.errors import ModelError
from dsposer_ros.evaluation.body_metrics import summarise, window_metrics
from dsposer_ros.evaluation.generalisation import EvalWindows
from dsposer_ros.geometry import rot6d_to_matrix
from dsposer_ros.inference.body_condition import UNCERTAINTY_TYPES
from dsposer_ros.inference.body_generator import (
    BodyWindowGenerator,
    GeneratedBodies,
    load_body_generator,
)
from dsposer_ros.inference.hand_prior import (
    head_relative_prior,
    interpolate_observations,
)
from dsposer_ros.inference.imputer import ImputedHands

ABLATIONS: Final = tuple(
    f"dsposer_{g}_{u}" for g in ("sample", "dropout", "embedding") for u in UNCERTAINTY_TYPES
)
ROW_ORDER: Final = (
    "vqvae_recon",
    "head_only",
    "interpolated_hands",
    "imputed_no_uncertainty",
    "dsposer",
    "dsposer_refined",
    *ABLATIONS,
    "regression",
    "dense_hands",
)
# Rows that do not depend on which hand frames a regime shows.
REGIME_FREE: Final = frozenset({"vqvae_recon", "head_only", "dense_hands"})
REGIMES: Final = ("cone90", "camera", "random35", "random70")
PAPER_REGIME: Final = "cone90"
SUBSETS: Final = ("test-dataset-1", "test-dataset-2", "heldout", "unseen_content")
BATCH: Final = 256


@dataclass
class TruthWindows:
    """Windows of one subset with their ground-truth bodies, world frame."""

    head: np.ndarray  # (N, T, 18)
    hands: np.ndarray  # (N, T, 2, 9)
    head_pose: np.ndarray  # (N, T, 7)
    joints: np.ndarray  # (N, T, 22, 3) m
    joint_rot6d: np.ndarray  # (N, T, 22, 6) global
    take: np.ndarray  # (N,)
    fps: float = 30.0
    offsets_m: np.ndarray = field(init=False)  # (N, 22, 3) the wearer's bones

    def __post_init__(self) -> None:
        self.offsets_m = encode_body(self.joints, self.joint_rot6d, self.head).offsets_m

    def __len__(self) -> int:
        return int(self.head.shape[0])

    def select(self, idx: np.ndarray) -> TruthWindows:
        return TruthWindows(
            self.head[idx],
            self.hands[idx],
            self.head_pose[idx],
            self.joints[idx],
            self.joint_rot6d[idx],
            self.take[idx],
            self.fps,
        )

    def eval_windows(self) -> EvalWindows:
        return EvalWindows(self.head, self.hands, self.head_pose)


def subsample(w: TruthWindows, max_windows: int) -> TruthWindows:
    """At most max_windows windows, evenly spread over the subset (0: all)."""
    if max_windows <= 0 or len(w) <= max_windows:
        return w
    return w.select(np.unique(np.linspace(0, len(w) - 1, max_windows).round().astype(int)))


def load_truth(split: str, window: int, stride: int, cache_dir: Path | None = None) -> TruthWindows:
    from dsposer_ros.data.windows import load_windows

    w = load_windows(split, window=window, stride=stride, cache_dir=cache_dir)
    return TruthWindows(
        np.asarray(w.head, np.float64),
        np.asarray(w.hands, np.float64),
        np.asarray(w.head_pose, np.float64),
        np.asarray(w.joints, np.float64),
        np.asarray(w.joint_rot6d, np.float64),
        w.take,
        w.fps,
    )


def subset_masks(take: np.ndarray) -> dict[str, np.ndarray]:
    """test-dataset-N masks of test-split windows, by take name."""
    names = take.astype(str)
    return {f"test-{d}": np.char.startswith(names, f"{d}_") for d in ("dataset-1", "dataset-2")}


def no_variance(hands: np.ndarray, observed: np.ndarray) -> ImputedHands:
    zeros = np.zeros_like(hands)
    return ImputedHands(hands, zeros, zeros.copy(), observed)


@dataclass
class Models:
    """What the rows run: the main generator, the regressor, the imputer, the VQ-VAE codec."""

    generator_dir: Path
    generator: BodyWindowGenerator
    regressor: BodyWindowGenerator
    imputer: Any  # inference.imputer.HandTrajectoryImputer
    codec: Any  # evaluation.body_reconstruction.OnnxBodyCodec
    hand_prior: np.ndarray  # (2, 9) head-relative mean hands (fallback of interpolation)
    forward_axis: int = 0
    threads: int = 2
    _ablation: dict[str, BodyWindowGenerator] = field(default_factory=dict)

    def ablation(self, row: str) -> BodyWindowGenerator:
        """The main generator with the guidance and uncertainty an ablation row names."""
        if row not in self._ablation:
            _, guidance, uncertainty = row.split("_")
            self._ablation[row] = load_body_generator(
                self.generator_dir, self.threads, guidance=guidance, uncertainty=uncertainty
            )
        return self._ablation[row]

    def refined(self) -> BodyWindowGenerator:
        """The main generator with its body refiner (ModelError where it has none)."""
        if "refined" not in self._ablation:
            try:
                self._ablation["refined"] = load_body_generator(
                    self.generator_dir, self.threads, refine=True
                )
            except TypeError as err:  # a backend without the option (the regressor)
                raise ModelError(f"{self.generator_dir}: no body refiner ({err})") from err
        return self._ablation["refined"]

    def head_only_source(self) -> BodyWindowGenerator:
        return self.generator if hasattr(self.generator, "generate_head_only") else self.regressor


def interpolated(models: Models, w: TruthWindows, vis: np.ndarray) -> ImputedHands:
    """Linear interpolation of the observed hands (all 9 values); the head-relative mean where a
    hand is never seen in the window (as generalisation.Baselines)."""
    fallback = head_relative_prior(w.head, models.hand_prior, models.forward_axis)
    obs = np.where(vis[..., None], w.hands, 0.0)
    return no_variance(interpolate_observations(obs, vis, fallback), vis)


def _batched(
    w: TruthWindows, make: Callable[[slice], tuple[np.ndarray, np.ndarray]]
) -> dict[str, np.ndarray]:
    """Per-window metrics (N,) of a row whose bodies make(sl) gives per batch of windows."""
    parts: list[dict[str, np.ndarray]] = []
    for i in range(0, len(w), BATCH):
        sl = slice(i, min(i + BATCH, len(w)))
        pos, rot = make(sl)
        true_rot = rot6d_to_matrix(w.joint_rot6d[sl])
        parts.append(window_metrics(pos, w.joints[sl], rot, true_rot, w.fps))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _bodies(out: GeneratedBodies) -> tuple[np.ndarray, np.ndarray]:
    return out.joints_m, out.rotations


def row_metrics(
    row: str,
    models: Models,
    w: TruthWindows,
    vis: np.ndarray | None,
    imputed: ImputedHands | None,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Per-window metrics of one row on windows w (vis / imputed: the regime's, where used)."""
    rng = np.random.default_rng(seed)

    def gen(g: BodyWindowGenerator, hands: ImputedHands) -> Callable:
        def make(sl: slice) -> tuple[np.ndarray, np.ndarray]:
            part = ImputedHands(*(getattr(hands, f)[sl] for f in _IMPUTED_FIELDS))
            return _bodies(g.generate(w.head[sl], part, w.offsets_m[sl], rng))

        return make

    if row == "vqvae_recon":
        from dsposer_ros.evaluation.body_reconstruction import reconstruct

        def recon(sl: slice) -> tuple[np.ndarray, np.ndarray]:
            pos, rot, _ = reconstruct(models.codec, w.joints[sl], w.joint_rot6d[sl], w.head[sl])
            return pos, rot

        return _batched(w, recon)
    if row == "head_only":
        src = models.head_only_source()
        return _batched(w, lambda sl: _bodies(src.generate_head_only(w.head[sl], w.offsets_m[sl])))
    if row == "dense_hands":
        return _batched(w, gen(models.generator, no_variance(w.hands, np.ones(vis_shape(w), bool))))
    if vis is None or imputed is None:
        raise ValueError(f"row {row!r} needs the regime's visibility and imputed hands")
    if row == "interpolated_hands":
        return _batched(w, gen(models.generator, interpolated(models, w, vis)))
    if row == "imputed_no_uncertainty":
        return _batched(w, gen(models.ablation("dsposer_mean_total"), imputed))
    if row == "dsposer":
        return _batched(w, gen(models.generator, imputed))
    if row == "dsposer_refined":
        return _batched(w, gen(models.refined(), imputed))
    if row == "regression":
        return _batched(w, gen(models.regressor, imputed))
    if row in ABLATIONS:
        return _batched(w, gen(models.ablation(row), imputed))
    raise ValueError(f"unknown row {row!r}; expected one of {ROW_ORDER}")


_IMPUTED_FIELDS: Final = ("mean", "aleatoric", "epistemic", "observed")


def vis_shape(w: TruthWindows) -> tuple[int, ...]:
    return w.hands.shape[:-1]


def hand_visible_share(vis: np.ndarray) -> float:
    """Share of frames with at least one hand visible."""
    return float(vis.any(axis=-1).mean()) if vis.size else float("nan")


def gap_recovered(rows: dict[str, dict]) -> dict[str, float]:
    """(head_only - row) / (head_only - dense_hands) MPJPE of each row; NaN without both ends."""
    try:
        lo, hi = rows["head_only"]["mpjpe_cm"], rows["dense_hands"]["mpjpe_cm"]
    except KeyError:
        return {}
    span = lo - hi
    return {
        k: (lo - r["mpjpe_cm"]) / span if span else float("nan")
        for k, r in rows.items()
        if k != "vqvae_recon"  # it sees the ground-truth body, not a point on that scale
    }


def summarise_rows(per_row: dict[str, dict[str, np.ndarray]], take: np.ndarray, sel=None) -> dict:
    """Table rows (ROW_ORDER order) from per-window metrics, over the windows sel (all if None);
    each row gets its gap_recovered."""
    out = {}
    for name in [*ROW_ORDER, *(k for k in per_row if k not in ROW_ORDER)]:
        if name in per_row:
            per = per_row[name] if sel is None else {k: v[sel] for k, v in per_row[name].items()}
            out[name] = summarise(per, take if sel is None else take[sel])
    for name, g in gap_recovered(out).items():
        out[name]["gap_recovered"] = g
    return out
