"""The body generator's run-time interface (numpy + onnxruntime, no torch): what the node, the
evaluation and the benchmark call, whatever model sits behind it.

    gen = load_body_generator("models/body_generator")      # kind read from its JSON
    out = gen.generate(head, imputed, offsets_m, rng)       # one call per batch of windows
    out.joints_m, out.rotations, out.position_std_m         # world frame, every frame of the window

A generator turns a batch of windows - head features (B, T, 18) in the world frame, the imputer's
output for them (inference.imputer.ImputedHands, batched (B, T, 2, D)) and the wearer's bone
offsets (B, 22, 3) - into body vectors (data.body_repr) for S samples, and assemble_bodies maps
those back to the world: the samples' 6D rotations are averaged (and re-orthonormalised by
rot6d_to_matrix), FK of that mean gives the published skeleton, and the spread of the samples'
own joint positions around it gives position_std_m.

Continuity between windows: ``context`` is whatever the previous call returned in
GeneratedBodies.context, with ``shift`` the number of frames the window has moved since. A
generator that can reuse it (the diffusion model keeps the codes of frames it already generated)
does; others ignore it. ``newest`` (None: all) limits the returned frames to the newest ones
of each window, which is all a live stream publishes (see assemble_bodies).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Protocol

import numpy as np

from dsposer_ros import skeleton
from dsposer_ros.data.body_repr import BODY_DIM, HEAD_POSITION, decode_body
from dsposer_ros.errors import ModelError
from dsposer_ros.inference.hand_window import canonical_frame
from dsposer_ros.inference.imputer import ImputedHands

GENERATOR_JSON: Final = "body_generator.json"


@dataclass(frozen=True)
class GeneratedBodies:
    """Bodies of B windows of T frames, world frame.

    joints_m (B, T, 22, 3), rotations (B, T, 22, 3, 3) global joint orientations,
    position_std_m (B, T, 22) RMS distance of the samples' joints from joints_m (0 for one
    sample), body (B, T, 132) the mean body vector, num_samples S, context: see module docstring.
    """

    joints_m: np.ndarray
    rotations: np.ndarray
    position_std_m: np.ndarray
    body: np.ndarray
    num_samples: int
    context: Any = None


class BodyWindowGenerator(Protocol):
    """What every generator backend provides."""

    window: int
    kind: str
    meta: dict

    def generate(
        self,
        head: np.ndarray,
        imputed: ImputedHands,
        offsets_m: np.ndarray,
        rng: np.random.Generator | None = None,
        context: Any = None,
        shift: int = 0,
        newest: int | None = None,
    ) -> GeneratedBodies: ...


def assemble_bodies(
    samples: np.ndarray,
    offsets_m: np.ndarray,
    head: np.ndarray,
    context: Any = None,
    newest: int | None = None,
    mean: np.ndarray | None = None,
) -> GeneratedBodies:
    """Body-vector samples (S, B, T, 132) of windows with head (B, T, 18) -> world bodies.

    newest: decode only the newest frames of each window (the stream publishes one or two of
    forty live); those frames come out exactly as in the whole window's decoding, the canonical
    frame being the window's either way. mean (B, T, 132): the body to publish instead of the
    samples' mean (the expected-code decoding); the spread is then the samples' around it."""
    if samples.ndim != 4 or samples.shape[-1] != BODY_DIM:
        raise ModelError(f"expected body samples (S, B, T, {BODY_DIM}), got {samples.shape}")
    head = np.asarray(head, dtype=np.float64)
    frame = canonical_frame(head)
    if mean is not None and mean.shape != samples.shape[1:]:
        raise ModelError(f"mean {mean.shape} does not match the samples {samples.shape}")
    if newest is not None:
        n = max(1, min(int(newest), samples.shape[2]))
        samples, head = samples[:, :, -n:], head[:, -n:]
        mean = None if mean is None else mean[:, -n:]
    head_m = head[..., HEAD_POSITION]
    mean = samples.mean(axis=0) if mean is None else np.asarray(mean, np.float64)
    s = samples.shape[0]
    # the mean and every sample through one FK: FK's cost is Python per joint, not per frame
    stacked = np.concatenate([mean[None], samples]) if s > 1 else mean[None]
    each, rot = decode_body(stacked, offsets_m[None], frame, head_m[None])
    joints, rot = each[0], rot[0]
    if s > 1:
        std = np.sqrt(((each[1:] - joints[None]) ** 2).sum(-1).mean(0))
    else:
        std = np.zeros(joints.shape[:-1])
    return GeneratedBodies(joints, rot, std, mean.astype(np.float32), s, context)


def default_offsets(meta: dict) -> np.ndarray:
    """The training skeleton's bone offsets (22, 3) m stored with a generator."""
    try:
        off = np.asarray(meta["default_offsets_m"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"generator config has no usable default_offsets_m: {err}") from err
    if off.shape != (skeleton.NUM_JOINTS, 3):
        raise ModelError(f"default_offsets_m must be (22, 3), got {off.shape}")
    return off


def load_body_generator(path: str | Path, threads: int = 2, **options: Any) -> BodyWindowGenerator:
    """The generator in directory ``path``; its JSON's ``kind`` picks the backend."""
    path = Path(path)
    try:
        meta = json.loads((path / GENERATOR_JSON).read_text())
        kind = str(meta["kind"])
    except (OSError, ValueError, KeyError) as err:
        raise ModelError(f"{path}: cannot read {GENERATOR_JSON}: {err}") from err
    if kind == "diffusion":
        from dsposer_ros.inference.diffusion_generator import DiffusionBodyGenerator

        return DiffusionBodyGenerator(path, meta, threads=threads, **options)
    if kind == "regression":
        from dsposer_ros.inference.regression_generator import RegressionBodyGenerator

        return RegressionBodyGenerator(path, meta, threads=threads, **options)
    raise ModelError(f"{path}: unknown generator kind {kind!r} (expected diffusion or regression)")


# The body generator node's parameters that are generator options, and the option each sets.
NODE_OPTIONS: Final = {
    "num_samples": "samples", "steps": "steps", "guidance": "guidance",
    "uncertainty": "uncertainty", "revise_frames": "revise_frames",
    "coupled_sampling": "coupled_sampling", "decode_expected": "decode_expected",
    "refine": "refine",
}  # fmt: skip


def generator_options(params: dict[str, Any]) -> dict[str, Any]:
    """The generator options set by the node's parameters (config/*.yaml); 0, "" and false
    leave the model's own."""
    return {opt: params[name] for name, opt in NODE_OPTIONS.items() if params.get(name)}


def load_with_options(path: Path, threads: int, options: dict[str, Any]) -> tuple[Any, list[str]]:
    """load_body_generator with the options its backend takes; -> (generator, options ignored).
    `refine` is ignored too where the model has no body refiner."""
    options, ignored = dict(options), []
    while True:
        try:
            return load_body_generator(path, threads=threads, **options), ignored
        except ModelError as err:
            # a diffusion model exported without a refiner still serves, unrefined
            if not options.get("refine") or "body refiner" not in str(err):
                raise
            ignored.append("refine")
            options.pop("refine")
        except TypeError as err:
            match = re.search(r"unexpected keyword argument '(\w+)'", str(err))
            if match is None or match.group(1) not in options:
                raise
            ignored.append(match.group(1))
            options.pop(match.group(1))
