"""The diffusion body generator at run time (numpy + onnxruntime): DSPoser's second stage.

    gen = load_body_generator("models/body_generator")            # kind "diffusion"
    out = gen.generate(head, imputed, offsets_m, rng)             # (B, T, ...) bodies
    out = gen.generate(head2, imputed2, offsets_m, rng, out.context, shift=1)

Per call: the conditions of the B windows are built S times (inference.body_condition, the
guidance mode and uncertainty type chosen; "sample" and "dropout" draw anew for each sample), the
S x B code sequences are denoised together from all-[MASK] in `steps` steps of the mask-and-replace
sampler (inference.discrete_diffusion), one denoiser run per step (samples whose inputs are equal
share one), decoded by the VQ-VAE's decoder graph (only the codes the newest frames depend on, when
only those are asked for) and assembled (inference.body_generator.assemble_bodies: mean
rotations, FK, spread). With decode_expected the published body is instead the decoding of the
expected code embeddings under the last step's distributions (the VQ-VAE's expected-code decoder,
training.expected_decoder), and the draws give only the spread. With refine, the body refiner
(training/body_refiner.py, ONNX beside the denoiser) corrects that body from the mean-guidance
conditions, and the draws move with it (the spread is unchanged); head-only conditions and
position-only hands, which it was not trained on, are left as generated.

Continuity: the returned context holds every sample's codes. Given it back with shift = frames the
window moved, the first T - shift frames keep those codes (fixed, clean) and only the new frames
are generated, so consecutive windows agree on the frames they share.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsposer_ros.errors import ModelError
from dsposer_ros.geometry import matrix_to_rot6d, rot6d_to_matrix
from dsposer_ros.inference.body_condition import (
    COND_DIM,
    GUIDANCE_MODES,
    UNCERTAINTY_TYPES,
    condition_features,
    select_variance,
)
from dsposer_ros.inference.body_generator import GeneratedBodies, assemble_bodies, default_offsets
from dsposer_ros.inference.discrete_diffusion import MaskReplaceSchedule, generate_codes
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.inference.providers import create_session


@dataclass(frozen=True)
class DiffusionContext:
    """What a window hands to the next: the codes (S, B, T) of every sample."""

    codes: np.ndarray


def _session(path: Path, threads: int, provider: str, on_note: Callable[[str], None] | None) -> Any:
    # no busy-waiting workers: on shared cores a spinning thread that loses its core stalls the
    # next parallel section (measured: p90 of a denoiser run 9 ms spinning, 2 ms not, loaded)
    return create_session(path, threads, provider, on_note, spinning=False)


def _verified(path: Path, sha256: str | None) -> Path:
    if not path.is_file():
        raise ModelError(f"missing {path}")
    if sha256 and hashlib.sha256(path.read_bytes()).hexdigest() != sha256:
        raise ModelError(f"{path}: sha256 does not match the generator's JSON (other export)")
    return path


def _decoder_reach(vqvae: Path, decoder: Any) -> int | None:
    """Earlier codes a decoded frame depends on, where the decoder takes any length (else None:
    decode whole windows). From the VQ-VAE's JSON (training.body_vqvae.decoder_reach)."""
    if not isinstance(decoder.get_inputs()[0].shape[1], str):
        return None  # exported with the time axis fixed at the window
    try:
        reach = json.loads((vqvae / "body_vqvae.json").read_text())["decoder_reach_frames"]
    except (OSError, ValueError, KeyError):
        return None
    return int(reach) if reach is not None else None


class DiffusionBodyGenerator:
    """VQ-Diffusion over the body VQ-VAE's codes; see the module docstring."""

    kind = "diffusion"

    def __init__(
        self,
        path: str | Path,
        meta: dict,
        threads: int = 2,
        steps: int | None = None,
        samples: int | None = None,
        guidance: str | None = None,
        uncertainty: str | None = None,
        provider: str = "cpu",
        on_note: Callable[[str], None] | None = None,
        revise_frames: int = 0,
        coupled_sampling: bool = False,
        decode_expected: bool = False,
        refine: bool | None = None,
    ) -> None:
        path = Path(path)
        # The published body decodes the expected code embedding under the last step's
        # distributions (training.expected_decoder) instead of averaging S decoded draws: no
        # sampling flicker in the stream; the S draws still give the spread.
        self.decode_expected = bool(decode_expected)
        # Sample s of S draws every code at the quantile (s + 0.5) / S of its distribution
        # instead of at a fresh uniform: a window generated afresh then agrees with the one
        # before wherever the distributions agree (live jitter; the model card).
        self.coupled_sampling = bool(coupled_sampling)
        if revise_frames < 0:
            raise ModelError(f"revise_frames must be >= 0, got {revise_frames}")
        # Of the frames a window shares with the previous one, the newest revise_frames get new
        # codes too (0: every shared frame keeps its codes). A code kept from the window in which
        # its frame was newest was chosen with the least context; revising costs continuity.
        self.revise_frames = int(revise_frames)
        self.meta = meta
        try:
            cfg = meta["model_config"]
            defaults = meta["defaults"]
            self.window = int(meta["window"])
            self.schedule = MaskReplaceSchedule(
                int(cfg["num_steps"]), int(cfg["codebook_size"]), float(cfg["gamma_end"])
            )
            denoiser = _verified(path / meta["denoiser_file"], meta.get("denoiser_sha256"))
            vq = meta["vqvae"]
            decoder = _verified(path / vq["path"] / vq["decoder_file"], vq.get("decoder_sha256"))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"{path}: incomplete diffusion generator config ({err})") from err
        self.offsets_m = default_offsets(meta)
        self.steps = int(steps if steps is not None else defaults["steps"])
        self.samples = int(samples if samples is not None else defaults["samples"])
        self.guidance = str(guidance if guidance is not None else defaults["guidance"])
        self.uncertainty = str(uncertainty if uncertainty is not None else defaults["uncertainty"])
        if self.guidance not in (*GUIDANCE_MODES, "head_only"):
            raise ModelError(f"guidance must be one of {GUIDANCE_MODES} or head_only")
        if self.uncertainty not in UNCERTAINTY_TYPES:
            raise ModelError(f"uncertainty must be one of {UNCERTAINTY_TYPES}")
        if self.steps < 1 or self.samples < 1:
            raise ModelError(f"steps and samples must be >= 1, got {self.steps}, {self.samples}")
        self.denoiser = _session(denoiser, threads, provider, on_note)
        self.decoder = _session(decoder, threads, provider, None)  # one note is enough
        self.decoder_reach = _decoder_reach(path / vq["path"], self.decoder)
        self.expected_decoder = None
        if vq.get("expected_decoder_file"):
            expected = path / vq["path"] / vq["expected_decoder_file"]
            expected = _verified(expected, vq.get("expected_decoder_sha256"))
            self.expected_decoder = _session(expected, threads, provider, None)
        elif self.decode_expected:
            raise ModelError(f"{path}: decode_expected needs an expected-code decoder; make one "
                             "with python -m dsposer_ros.training.expected_decoder")  # fmt: skip
        self.refiner = None
        refiner = meta.get("refiner")
        self.refine = bool(defaults.get("refine", False) if refine is None else refine)
        self.refiner_hand_dimensions = int((refiner or {}).get("hand_dimensions", 9))
        if refiner:
            file = _verified(path / refiner["file"], refiner.get("sha256"))
            self.refiner = _session(file, threads, provider, None)
        elif self.refine:
            raise ModelError(f"{path}: refine needs a body refiner; train one with "
                             "training.train_regressor --refine-data, export with "
                             "training.export_refiner")  # fmt: skip

    def conditions(
        self,
        head: np.ndarray,
        imputed: ImputedHands,
        rng: np.random.Generator,
        guidance: str | None = None,
    ) -> np.ndarray:
        """Conditions (S * B, T, 62) of the S samples (sample-major)."""
        s = self.samples
        head_s = np.tile(head, (s, 1, 1))
        guidance = guidance or self.guidance
        if guidance == "head_only":
            from dsposer_ros.inference.body_condition import head_only_condition

            return head_only_condition(head_s, imputed.mean.shape[-1])
        var = select_variance(imputed.aleatoric, imputed.epistemic, self.uncertainty)
        mean_s = np.tile(imputed.mean, (s, 1, 1, 1))
        var_s = np.tile(var, (s, 1, 1, 1))
        return condition_features(head_s, mean_s, var_s, guidance, rng)  # type: ignore[arg-type]

    def _fixed(self, context: Any, shift: int, n: int) -> tuple[np.ndarray | None, int]:
        """Codes (S * B, T) to keep and how many leading frames, from the previous window."""
        if not isinstance(context, DiffusionContext) or not 0 <= shift < self.window:
            return None, 0
        prev = context.codes
        if prev.shape[0] * prev.shape[1] != n or prev.shape[-1] != self.window:
            return None, 0  # other batch or sample count: start afresh
        keep = self.window - shift - self.revise_frames
        if keep <= 0:
            return None, 0
        fixed = np.full((n, self.window), self.schedule.mask_token, dtype=np.int64)
        fixed[:, :keep] = prev.reshape(n, self.window)[:, shift : shift + keep]
        return fixed, keep

    def generate(
        self,
        head: np.ndarray,
        imputed: ImputedHands,
        offsets_m: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        context: Any = None,
        shift: int = 0,
        guidance: str | None = None,
        newest: int | None = None,
    ) -> GeneratedBodies:
        """guidance: this call's mode instead of the configured one (e.g. "head_only");
        newest: bodies of the newest frames only (the context still covers the window)."""
        head = np.asarray(head, dtype=np.float64)
        if head.ndim != 3 or head.shape[1] != self.window:
            raise ModelError(f"head must be (B, {self.window}, 18), got {head.shape}")
        rng = rng if rng is not None else np.random.default_rng()
        b = head.shape[0]
        n = self.samples * b
        cond = self.conditions(head, imputed, rng, guidance)
        if cond.shape != (n, self.window, COND_DIM):
            raise ModelError(f"conditions {cond.shape} do not fit the window")

        # Samples that share their conditions (mean or head-only guidance) share the first
        # step's input too (all [MASK]): one denoiser run per window instead of one per sample
        # (then more samples cost only their decoding; the model card's latency table).
        s = self.samples
        same_cond = s > 1 and bool((cond.reshape(s, b, -1) == cond[:b].reshape(1, b, -1)).all())

        def denoise(tokens: np.ndarray, step: np.ndarray) -> np.ndarray:
            feed = {"tokens": tokens, "step": step, "cond": cond[: len(tokens)]}
            return self.denoiser.run(None, feed)[0]

        fixed, keep = self._fixed(context, shift, n)
        quantiles = None
        if self.coupled_sampling:  # rows are sample-major: row r is sample r // b
            quantiles = (np.arange(n) // b + 0.5) / self.samples
        groups = s if same_cond and not keep else 1
        if self.decode_expected and self.expected_decoder is None:
            raise ModelError("decode_expected: this VQ-VAE has no expected-code decoder")
        probs: list[np.ndarray] | None = [] if self.decode_expected else None
        codes = generate_codes(
            denoise, self.schedule, (n, self.window), self.steps, rng, fixed, keep, quantiles,
            groups, probs,
        )
        # never trained on head-only conditions nor on position-only hands (video, Ego-Exo4D:
        # 0.4 cm worse on the converted walk bag): those stay the generator's own
        refine = (self.refine and (guidance or self.guidance) != "head_only"
                  and imputed.mean.shape[-1] == self.refiner_hand_dimensions)  # fmt: skip
        if refine and self.refiner is None:
            raise ModelError("refine: this generator has no body refiner")
        span = self.window  # frames of the draws decoded
        if newest is not None and self.decoder_reach is not None and (probs or not refine):
            # the newest frames need only their codes and decoder_reach before them (refined
            # from the mean of the draws, those need every frame: the refiner sees the window)
            span = min(self.window, max(1, int(newest)) + self.decoder_reach)
        body = self.decoder.run(None, {"codes": codes[:, -span:]})[0]
        body = body.reshape(self.samples, b, span, -1)
        mean = None
        if probs:  # one row per window when the samples shared the denoiser run, else S x B
            frames = self.window if refine else span
            feed = {"code_probs": probs[-1][:, -frames:].astype(np.float32)}
            expected = self.expected_decoder.run(None, feed)[0]  # type: ignore[union-attr]
            mean = expected.reshape(-1, b, frames, expected.shape[-1]).mean(axis=0)
        if refine:  # the whole window's body: the refiner looks at every frame
            mean = body.mean(axis=0) if mean is None else mean
            refined = self.refiner.run(None, {  # type: ignore[union-attr]
                "cond": self._mean_conditions(head, imputed, cond, guidance or self.guidance, b),
                "body": mean.astype(np.float32),
            })[0]  # fmt: skip
            body = corrected_draws(body, mean[:, -span:], refined[:, -span:])
            mean = refined[:, -span:]
        offsets = self.offsets_m if offsets_m is None else np.asarray(offsets_m, np.float64)
        offsets = np.broadcast_to(offsets, (b, *self.offsets_m.shape))
        ctx = DiffusionContext(codes.reshape(self.samples, b, self.window))
        return assemble_bodies(body.astype(np.float64), offsets, head, ctx, newest, mean)

    def _mean_conditions(
        self, head: np.ndarray, imputed: ImputedHands, cond: np.ndarray, guidance: str, b: int
    ) -> np.ndarray:
        """The refiner's conditions (B, T, 62): mean guidance, as it was trained."""
        if guidance == "mean":  # the samples' own
            return cond[:b].astype(np.float32)
        var = select_variance(imputed.aleatoric, imputed.epistemic, self.uncertainty)
        return condition_features(head, imputed.mean, var, "mean", None).astype(np.float32)

    def generate_head_only(
        self,
        head: np.ndarray,
        offsets_m: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> GeneratedBodies:
        """Bodies from the head alone (every hand flag 0; 5 % of the training windows were so):
        the head-only row of the evaluation. Seeded by default, so the row is reproducible."""
        shape = (*np.shape(head)[:-1], 2, 9)
        zeros = np.zeros(shape)
        none = ImputedHands(zeros, zeros, zeros, np.zeros(shape[:-1], bool))
        rng = rng if rng is not None else np.random.default_rng(0)
        return self.generate(head, none, offsets_m, rng, guidance="head_only")


def corrected_draws(draws: np.ndarray, body: np.ndarray, refined: np.ndarray) -> np.ndarray:
    """The draws (S, B, T, 132) turned by the refiner's correction of the body they spread about
    (B, T, 132 -> refined): per joint the rotation taking the body's to the refined one,
    applied to each draw's, so the draws keep their spread about the published body (adding the
    6D residual instead shrank it by 14 % where the correction is large)."""
    def rot(x: np.ndarray) -> np.ndarray:
        return rot6d_to_matrix(x.reshape(*x.shape[:-1], -1, 6))

    turn = rot(refined) @ np.swapaxes(rot(body), -1, -2)
    out = matrix_to_rot6d(turn[None] @ rot(draws))
    return out.reshape(draws.shape).astype(draws.dtype)
