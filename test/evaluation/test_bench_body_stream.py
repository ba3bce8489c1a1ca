"""bench_body_stream's delayed windows: a window reaches the stream `delay_ms` after its newest
frame, so a head pose answered at once (large carry_ahead) gets a body that old, while the
live.yaml setting waits and answers from the frame nearest its stamp."""

from __future__ import annotations

import numpy as np

from dsposer_ros.evaluation.bench_body_stream import run_stream, stream_inputs
from dsposer_ros.inference.body_generator import default_offsets, load_body_generator
from dsposer_ros.inference.body_stream import BodyStream
from dsposer_ros.resources import find_resource

BAG = find_resource("bags/bandai_test_walk")
PERIOD_NS = round(1e9 / 30)


def _bodies(delay_ms: float, carry_ahead: float) -> list:
    generator = load_body_generator(find_resource("models/body_regressor"), threads=1)
    inputs = stream_inputs(BAG, frames=90, head_rate_hz=60, stride=1, min_frames=1)
    stream = BodyStream(generator, default_offsets(generator.meta), carry_ahead=carry_ahead,
                        rng=np.random.default_rng(0))  # fmt: skip
    bodies, _ = run_stream(stream, inputs, delay_ms=delay_ms)
    assert len(bodies) == len(inputs.heads)  # one body per head pose either way
    return bodies


def test_waiting_answers_from_the_nearest_frame_whatever_the_delay() -> None:
    for body in _bodies(delay_ms=100, carry_ahead=0.75):
        assert abs(body.stamp_ns - body.frame_ns) <= PERIOD_NS // 2 + 1


def test_answering_at_once_answers_from_a_body_as_old_as_the_delay() -> None:
    age_ns = np.array([b.stamp_ns - b.frame_ns for b in _bodies(delay_ms=100, carry_ahead=12)])
    assert age_ns[10:].min() >= 100e6  # the first poses: before any window, they waited
    assert np.median(age_ns[10:]) < 100e6 + PERIOD_NS
