"""The deterministic body generator (numpy + onnxruntime): the AvatarPoser-style regressor of
training/body_regressor.py, behind the BodyWindowGenerator interface of inference.body_generator.

    gen = load_body_generator("models/body_regressor")          # kind "regression"
    out = gen.generate(head, imputed, offsets_m)                  # one sample, position_std 0

Conditions are built by inference.body_condition with the guidance the model was exported with
("mean": the imputed mean, no uncertainty) unless the caller picks another. The distribution
embedding feeds log variances that a model trained without them has never seen, so it is refused
unless the model was trained with it. ``context`` and ``shift`` are ignored: every window is
regressed from its own conditions.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.errors import ModelError
from dsposer_ros.inference.body_condition import (
    COND_DIM,
    GUIDANCE_MODES,
    UNCERTAINTY_TYPES,
    condition_features,
    head_only_condition,
    select_variance,
)
from dsposer_ros.inference.body_generator import GeneratedBodies, assemble_bodies
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.inference.providers import create_session


class RegressionBodyGenerator:
    kind = "regression"

    def __init__(
        self,
        path: str | Path,
        meta: dict,
        threads: int = 2,
        guidance: str | None = None,
        uncertainty: str | None = None,
        verify_hash: bool = True,
        provider: str = "cpu",
        on_note: Callable[[str], None] | None = None,
    ) -> None:
        self.path = Path(path)
        self.meta = meta
        try:
            self.window = int(meta["window"])
            onnx_path = self.path / str(meta["onnx_file"])
            trained = tuple(meta.get("guidance_modes_trained", ("mean",)))
            self.guidance = str(guidance or meta.get("guidance", "mean"))
            self.uncertainty = str(uncertainty or meta.get("uncertainty", "total"))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{self.path}: bad regression generator config: {err}") from err
        if self.guidance not in GUIDANCE_MODES:
            raise ModelError(f"guidance must be one of {GUIDANCE_MODES}, got {self.guidance!r}")
        if self.guidance == "embedding" and "embedding" not in trained:
            raise ModelError(
                f"{self.path}: trained with guidance {trained}; the distribution embedding "
                "feeds inputs it has never seen"
            )
        if self.uncertainty not in UNCERTAINTY_TYPES:
            raise ModelError(
                f"uncertainty must be one of {UNCERTAINTY_TYPES}, got {self.uncertainty!r}"
            )
        try:
            blob = onnx_path.read_bytes()
        except OSError as err:
            raise ModelError(f"{self.path}: cannot read the regressor graph: {err}") from err
        digest = hashlib.sha256(blob).hexdigest()
        if verify_hash and meta.get("sha256") and digest != meta["sha256"]:
            raise ModelError(f"{onnx_path}: sha256 does not match {meta['sha256']}")
        self.session = create_session(blob, threads, provider, on_note, spinning=False)

    def conditions(
        self, head: np.ndarray, imputed: ImputedHands, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Condition vectors (B, T, 62) of a batch of windows under this generator's guidance."""
        variance = select_variance(imputed.aleatoric, imputed.epistemic, self.uncertainty)
        return condition_features(head, imputed.mean, variance, self.guidance, rng)

    def regress(self, cond: np.ndarray) -> np.ndarray:
        """Conditions (B, T, 62) -> body vectors (B, T, 132)."""
        cond = np.asarray(cond, dtype=np.float32)
        if cond.ndim != 3 or cond.shape[1:] != (self.window, COND_DIM):
            raise ModelError(f"conditions must be (B, {self.window}, {COND_DIM}), got {cond.shape}")
        return self.session.run(None, {"cond": cond})[0]

    def generate(
        self,
        head: np.ndarray,
        imputed: ImputedHands,
        offsets_m: np.ndarray,
        rng: np.random.Generator | None = None,
        context: Any = None,
        shift: int = 0,
        newest: int | None = None,
    ) -> GeneratedBodies:
        body = self.regress(self.conditions(head, imputed, rng))
        return assemble_bodies(body[None], offsets_m, head, newest=newest)

    def generate_head_only(self, head: np.ndarray, offsets_m: np.ndarray) -> GeneratedBodies:
        """Bodies from the head alone (no hand given: the head-only row)."""
        body = self.regress(head_only_condition(head))
        return assemble_bodies(body[None], offsets_m, head)
