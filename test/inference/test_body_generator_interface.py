"""assemble_bodies: body-vector samples back to world skeletons, the spread of the samples; the
node's parameters as generator options, loaded with what the backend takes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dsposer_ros.data.body_repr import encode_body
from dsposer_ros.errors import ModelError
from dsposer_ros.inference.body_generator import (
    GENERATOR_JSON,
    assemble_bodies,
    default_offsets,
    generator_options,
    load_body_generator,
    load_with_options,
)
from dsposer_ros.training.body_data import synthetic_takes


def _windows() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    (_, joints, rot6d, head), *_ = synthetic_takes(1, 80, seed=3)
    j = np.stack([joints[:40], joints[40:]])
    r = np.stack([rot6d[:40], rot6d[40:]])
    h = np.stack([head[:40], head[40:]])
    return j, r, h


def test_one_exact_sample_gives_the_true_skeleton_and_no_spread() -> None:
    joints, rot6d, head = _windows()
    w = encode_body(joints, rot6d, head)
    out = assemble_bodies(w.body[None], w.offsets_m, head)
    assert np.abs(out.joints_m - joints).max() < 1e-4
    assert out.num_samples == 1 and np.all(out.position_std_m == 0)
    assert out.rotations.shape == (2, 40, 22, 3, 3)


def test_samples_spread_into_position_std() -> None:
    joints, rot6d, head = _windows()
    w = encode_body(joints, rot6d, head)
    rng = np.random.default_rng(0)
    samples = w.body[None] + rng.normal(0, 0.05, (8, *w.body.shape))
    out = assemble_bodies(samples, w.offsets_m, head)
    assert out.num_samples == 8
    others = [j for j in range(22) if j != 15]
    assert np.all(out.position_std_m[..., others] > 0)
    # the head joint is placed on the headset in every sample: no spread there
    assert out.position_std_m[..., 15].max() < 1e-9
    assert np.abs(out.joints_m - joints).mean() < 0.05


def test_bad_inputs_are_model_errors(tmp_path) -> None:
    with pytest.raises(ModelError):
        assemble_bodies(np.zeros((2, 40, 132)), np.zeros((2, 22, 3)), np.zeros((2, 40, 18)))
    with pytest.raises(ModelError):
        default_offsets({"default_offsets_m": [[0, 0, 0]]})
    with pytest.raises(ModelError):
        load_body_generator(tmp_path)
    (tmp_path / GENERATOR_JSON).write_text(json.dumps({"kind": "guess"}))
    with pytest.raises(ModelError, match="unknown generator kind"):
        load_body_generator(tmp_path)


def test_node_parameters_become_the_options_their_backend_takes() -> None:
    params = {"num_samples": 16, "steps": 0, "guidance": "mean", "uncertainty": "",
              "revise_frames": 0, "coupled_sampling": True, "blend_frames": 5}  # fmt: skip
    options = generator_options(params)
    assert options == {"samples": 16, "guidance": "mean", "coupled_sampling": True}
    from pathlib import Path

    models = Path(__file__).resolve().parents[2] / "models"
    gen, ignored = load_with_options(models / "body_generator", 1, options)
    assert (gen.samples, gen.guidance, gen.coupled_sampling) == (16, "mean", True) and not ignored
    reg, ignored = load_with_options(models / "body_regressor", 1, options)
    assert reg.kind == "regression" and sorted(ignored) == ["coupled_sampling", "samples"]
