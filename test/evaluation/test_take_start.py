"""The live stream's inputs start afresh where the imputation node does: after a gap between
takes and at a forced restart, with as few frames as `min_frames`."""

from __future__ import annotations

import numpy as np

from dsposer_ros.evaluation.bench_body_stream import stream_inputs
from dsposer_ros.evaluation.take_start import start_index
from dsposer_ros.resources import find_resource

BAG = find_resource("bags/bandai_demo_hands")  # takes 1 s apart; the second from frame 192


def test_windows_never_span_a_gap_and_start_with_min_frames() -> None:
    inputs = stream_inputs(BAG, frames=300, stride=1, min_frames=1, restarts={100})
    stamps = [h.stamp_ns for h in inputs.heads]
    gaps = [i for i in range(1, len(stamps)) if stamps[i] - stamps[i - 1] > 5e8]
    assert gaps == [192]
    windows = [inputs.windows[i] for i in sorted(inputs.windows)]
    assert len(windows) == len(stamps)  # min_frames 1, stride 1: one window per frame
    for w in windows:
        assert np.all(np.diff(w.stamps_ns) < 5e8)  # no window reaches across the gap
    starts = [i for i in sorted(inputs.windows) if len(inputs.windows[i].stamps_ns) == 1]
    assert starts == [0, 100, 192]
    since = start_index(inputs, {100})
    assert [since[stamps[i]] for i in (0, 99, 100, 139, 191, 192, 201)] == [0, 99, 0, 39, 91, 0, 9]


def test_the_offline_setting_waits_for_ten_frames() -> None:
    inputs = stream_inputs(BAG, frames=240, stride=1, min_frames=10)
    first_after_gap = min(i for i in inputs.windows if i >= 192)
    assert first_after_gap == 201 and len(inputs.windows[first_after_gap].stamps_ns) == 10
