"""The live rows of the body evaluation: windows stitched into sequences and back, and the live
generation order (window k from window k-1's context, shift 1, its newest frame published)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from dsposer_ros import skeleton
from dsposer_ros.evaluation.body_live import (
    ROW_SETTINGS,
    LiveSequence,
    contiguous_runs,
    cut,
    generate_live,
    live_generation,
    row_stream,
    smooth_stream,
    stitch,
)
from dsposer_ros.inference.imputer import ImputedHands

T = 6
REPO = Path(__file__).resolve().parents[2]


def _windows(seq: np.ndarray, stride: int) -> np.ndarray:
    return np.stack([seq[s : s + T] for s in range(0, len(seq) - T + 1, stride)])


def test_windows_stitch_into_their_sequence_and_cut_back() -> None:
    a = np.random.default_rng(0).normal(size=(20, 3))
    b = np.random.default_rng(1).normal(size=(14, 3))
    wa, wb = _windows(a, 2), _windows(b, 2)
    head = np.concatenate([wa, wb])
    take = np.array(["a"] * len(wa) + ["b"] * len(wb))
    runs = contiguous_runs(head, take, 2)
    assert [len(r) for r in runs] == [len(wa), len(wb)]
    assert np.array_equal(stitch(head, runs[0], 2), a[: 2 * (len(wa) - 1) + T])
    assert np.array_equal(cut(stitch(head, runs[1], 2), len(wb), 2, T), wb)
    # a window left out (subsampled) breaks the run
    kept = np.delete(np.arange(len(head)), 3)
    assert [len(r) for r in contiguous_runs(head[kept], take[kept], 2)] == [3, len(wa) - 4, len(wb)]


@dataclass
class _Out:
    joints_m: np.ndarray
    rotations: np.ndarray
    context: object


@dataclass
class _Context:
    codes: np.ndarray  # (S, B, T) as the diffusion generator's


class _RecordingGenerator:
    """Each frame's body encodes (window's first head value, frame index); records the calls."""

    window = T

    def __init__(self) -> None:
        self.calls: list[tuple[int, int, int | None]] = []
        self.guidance, self.coupled_sampling = "sample", False
        self.settings: set[tuple[str, bool]] = set()

    def generate(self, head, imputed, offsets_m, rng, context=None, shift=0, newest=None) -> _Out:
        self.settings.add((self.guidance, getattr(self, "coupled_sampling", None)))
        b = head.shape[0]
        if context is not None:
            assert context.codes.shape == (1, b, T)  # sliced to the active sequences
            assert np.array_equal(context.codes[0, :, 0], head[:, 0, 0] - shift)
        self.calls.append((b, shift, None if context is None else context.codes.shape[1]))
        joints = np.zeros((b, T, skeleton.NUM_JOINTS, 3))
        joints[..., 0] = head[:, :1, :1]  # the window's first frame's value
        joints[..., 1] = np.arange(T)[None, :, None]
        rot = np.broadcast_to(np.eye(3), (b, T, skeleton.NUM_JOINTS, 3, 3)).copy()
        n = T if newest is None else newest  # the newest frames only, as the real generators
        return _Out(joints[:, -n:], rot[:, -n:], _Context(head[None, :, :, 0].copy()))


def _sequence(length: int, start: float) -> LiveSequence:
    head = np.zeros((length, 18))
    head[:, 0] = start + np.arange(length)  # frame f's value: start + f
    zeros = np.zeros((T, 2, 9))
    imputed = [ImputedHands(zeros, zeros, zeros, np.zeros((T, 2), bool))] * (length - T + 1)
    return LiveSequence(head, np.zeros((length, 2, 9)), np.zeros((length, 7)),
                        np.zeros((22, 3)), np.zeros((length, 2), bool), imputed)  # fmt: skip


def test_every_frame_after_the_first_window_is_the_newest_frame_of_its_window() -> None:
    gen = _RecordingGenerator()
    seqs = [_sequence(10, 0.0), _sequence(8, 100.0)]
    streams = generate_live(gen, seqs, T, np.random.default_rng(0))
    # calls: first window (no context), then shift 1 while each sequence has windows left
    assert gen.calls == [(2, 0, None), (2, 1, 2), (2, 1, 2), (1, 1, 1), (1, 1, 1)]
    for seq, (joints, _) in zip(seqs, streams, strict=True):
        first_of_window = joints[:, 0, 0]
        index_in_window = joints[:, 0, 1]
        length = len(seq.head)
        assert np.array_equal(index_in_window[:T], np.arange(T))  # first window: all frames
        assert np.all(index_in_window[T:] == T - 1)  # then the newest frame only
        # the body of frame f comes from the window starting at f - T + 1
        want = seq.head[np.maximum(np.arange(length) - T + 1, 0), 0]
        assert np.array_equal(first_of_window, want)


def test_the_afresh_row_gives_no_window_a_context() -> None:
    gen = _RecordingGenerator()
    seqs = [_sequence(10, 0.0), _sequence(8, 100.0)]
    chained = generate_live(_RecordingGenerator(), seqs, T, np.random.default_rng(0))
    afresh = generate_live(gen, seqs, T, np.random.default_rng(0), chain=False)
    assert gen.calls == [(2, 0, None), (2, 0, None), (2, 0, None), (1, 0, None), (1, 0, None)]
    for (a, _), (b, _) in zip(chained, afresh, strict=True):
        assert np.array_equal(a, b)  # the same frames from the same windows


def test_each_live_row_runs_its_settings_and_restores_them() -> None:
    models = SimpleNamespace(generator=_RecordingGenerator(), regressor=_RecordingGenerator())
    seqs = [_sequence(10, 0.0), _sequence(8, 100.0)]
    row_stream("dsposer_live_coupled", models, seqs, T, 0)
    gen = models.generator
    assert gen.settings == {("mean", True)} and all(c[2] is None for c in gen.calls)  # afresh
    assert (gen.guidance, gen.coupled_sampling) == ("sample", False)  # restored
    gen.settings.clear()
    row_stream("dsposer_live_chained", models, seqs, T, 0)
    assert gen.settings == {("sample", False)} and gen.calls[-1][2] is not None  # chained
    row_stream("regression_live", models, seqs, T, 0)
    assert models.regressor.calls and len(gen.calls) == 10
    # a generator without sampling (the regressor as the main model) runs the row without it
    del gen.coupled_sampling
    row_stream("dsposer_live_coupled", models, seqs, T, 0)
    assert gen.guidance == "sample" and not hasattr(gen, "coupled_sampling")


def test_dsposer_live_generates_as_config_live_yaml_says(tmp_path: Path) -> None:
    assert ROW_SETTINGS["dsposer_live"] == live_generation(REPO / "config" / "live.yaml")
    other = tmp_path / "live.yaml"
    other.write_text("body_generator:\n  ros__parameters:\n    guidance: ''\n")
    assert live_generation(other) == (True, {})  # the node's defaults: chained, model's own
    other.write_text("body_generator:\n  ros__parameters:\n    chain_context: false\n"
                     "    guidance: dropout\n    coupled_sampling: true\n")  # fmt: skip
    assert live_generation(other) == (False, {"guidance": "dropout", "coupled_sampling": True})
    other.write_text("body_generator:\n  ros__parameters:\n    num_samples: 16\n")
    assert live_generation(other) == (True, {"samples": 16})  # 0 would leave the model's own


def test_sequences_must_come_longest_first() -> None:
    with pytest.raises(ValueError, match="longest first"):
        generate_live(_RecordingGenerator(), [_sequence(8, 0), _sequence(10, 0)], T,
                      np.random.default_rng(0))  # fmt: skip


def test_smoothing_keeps_the_head_and_a_still_body() -> None:
    joints = np.random.default_rng(0).normal(size=(1, 22, 3)).repeat(30, 0)
    joints += np.linspace(0, 1, 30)[:, None, None]  # the whole body moves with the head
    out = smooth_stream(joints, 30.0, (1.0, 2.0, 5.0))
    np.testing.assert_allclose(out, joints, atol=1e-9)
    noisy = joints + np.random.default_rng(1).normal(scale=0.01, size=joints.shape)
    noisy[:, skeleton.HEAD] = joints[:, skeleton.HEAD]
    smoothed = smooth_stream(noisy, 30.0, (1.0, 2.0, 5.0))
    np.testing.assert_array_equal(smoothed[:, skeleton.HEAD], noisy[:, skeleton.HEAD])
    assert np.abs(np.diff(smoothed, axis=0)).mean() < np.abs(np.diff(noisy, axis=0)).mean()
