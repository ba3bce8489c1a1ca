"""Batches for the imputer: augmented windows from takes, visibility regimes, model inputs.

Training windows come from training.augment.TakeSampler (whole takes, augmented); visibility is
drawn per (window, hand) from signals.visibility_regimes ("mixed") or is the paper's 90 deg cone
("cone90"). Validation windows are the fixed val-split windows with seeded regimes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dsposer_ros.geometry import quat_to_matrix
from dsposer_ros.inference.hand_prior import fit_head_relative_mean, prior_inputs
from dsposer_ros.inference.hand_window import (
    CanonicalisationConfig,
    Normalisation,
    canonical_frame,
    canonicalise_hands,
    canonicalise_head,
    compute_normalisation,
    prepare_model_inputs,
)
from dsposer_ros.signals.visibility_regimes import RegimeMix, cone_mask, sample_mixed
from dsposer_ros.training.augment import TakeSampler, window_arrays


@dataclass
class Batch:
    """Model inputs and targets, normalised canonical; leading shape (N,) or (M, B)."""

    head: torch.Tensor  # (..., T, 18)
    hands: torch.Tensor  # (..., T, 2, D) ground truth of every frame (inputs use `visible`)
    visible: torch.Tensor  # (..., T, 2) bool
    prior: torch.Tensor  # (..., T, 2, D)
    gap: torch.Tensor  # (..., T, 2, 3)

    def __getitem__(self, idx: object) -> Batch:
        return Batch(*(getattr(self, f)[idx] for f in ("head", "hands", "visible", "prior", "gap")))

    def view(self, m: int, b: int) -> Batch:
        return Batch(
            *(
                getattr(self, f).reshape(m, b, *getattr(self, f).shape[1:])
                for f in ("head", "hands", "visible", "prior", "gap")
            )
        )

    def to(self, device: torch.device) -> Batch:
        fields = ("head", "hands", "visible", "prior", "gap")
        return Batch(*(getattr(self, f).to(device) for f in fields))

    def __len__(self) -> int:
        return int(self.head.shape[0])


def draw_visibility(
    regimes: str,
    head_pos: np.ndarray,
    head_rot: np.ndarray,
    wrist_pos: np.ndarray,
    rng: np.random.Generator,
    mix: RegimeMix | None = None,
) -> np.ndarray:
    if regimes == "cone90":
        return cone_mask(head_pos, head_rot, wrist_pos, 90.0)
    if regimes == "mixed":
        return sample_mixed(head_pos, head_rot, wrist_pos, rng, mix)
    raise ValueError(f"unknown regimes {regimes!r}")


@dataclass
class Preparation:
    """What turns world-frame windows into model inputs (stored with the model)."""

    norm: Normalisation
    canon: CanonicalisationConfig
    prior_offsets: np.ndarray  # (2, D) head-relative mean hand vectors
    prior_kind: str = "world"  # inference.hand_prior.PRIOR_KINDS

    def batch(self, head: np.ndarray, hands: np.ndarray, visible: np.ndarray) -> Batch:
        all_vis = np.ones_like(visible)
        head_n, hands_n, frame = prepare_model_inputs(head, hands, all_vis, self.norm, self.canon)
        prior_n, gap = prior_inputs(
            head, hands, visible, self.prior_offsets, self.norm, frame, self.canon.forward_axis,
            kind=self.prior_kind,
        )
        return Batch(
            torch.from_numpy(head_n),
            torch.from_numpy(hands_n),
            torch.from_numpy(np.ascontiguousarray(visible)),
            torch.from_numpy(prior_n),
            torch.from_numpy(gap),
        )


def fit_preparation(
    head: np.ndarray, hands: np.ndarray, canon: CanonicalisationConfig, prior_kind: str = "world"
) -> Preparation:
    frame = canonical_frame(head, canon.forward_axis, canon.subtract_z)
    norm = compute_normalisation(canonicalise_head(head, frame), canonicalise_hands(hands, frame))
    return Preparation(norm, canon, fit_head_relative_mean(head, hands, canon.forward_axis),
                       prior_kind)


class TrainBatches:
    """Augmented training batches with visibility regimes."""

    def __init__(self, sampler: TakeSampler, hand_dim: int, regimes: str, seed: int) -> None:
        self.sampler, self.hand_dim, self.regimes = sampler, hand_dim, regimes
        self.rng = np.random.default_rng(seed)

    def world(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        head, hands, poses = window_arrays(self.sampler.sample(n), self.hand_dim)
        vis = draw_visibility(
            self.regimes, poses.head_pos, poses.head_rot, poses.wrist_pos, self.rng
        )
        return head, hands, vis


def val_visibility(
    head_pose: np.ndarray, hands: np.ndarray, regimes: str, seed: int = 123
) -> np.ndarray:
    """Seeded visibility of fixed windows (head_pose (N, T, 7), hands (N, T, 2, D))."""
    rot = quat_to_matrix(head_pose[..., 3:].astype(np.float64))
    return draw_visibility(
        regimes,
        head_pose[..., :3].astype(np.float64),
        rot,
        hands[..., :3].astype(np.float64),
        np.random.default_rng(seed),
    )
