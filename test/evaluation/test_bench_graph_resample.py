"""bench-graph's head resampling (evaluation/bench_graph.resample_bag) on the bundled demo bag:
the rate asked for inside every take, gaps between takes kept, and each take's last pose held
one period on (a headset streams on; without it the hands of a take's last frame waited for the
next take's first pose to be paired)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.bench_graph import _bag_head_stamps, resample_bag

BAG = Path(__file__).resolve().parents[2] / "bags" / "bandai_demo_hands"


def test_resampled_heads_cover_every_take_to_its_last_frame(tmp_path: Path) -> None:
    own = np.array(_bag_head_stamps(BAG))
    played = np.array(resample_bag(BAG, tmp_path / "bag60", 60.0))
    assert np.array_equal(played, np.array(_bag_head_stamps(tmp_path / "bag60")))
    step = np.diff(played)
    period = round(1e9 / 60)
    inside = step < 0.5e9
    assert np.allclose(step[inside], period, atol=1)
    ends = np.append(own[np.flatnonzero(np.diff(own) > 0.5e9)], own[-1])
    starts = np.append(own[0], own[1:][np.diff(own) > 0.5e9])
    assert len(ends) >= 2 and (~inside).sum() == len(ends) - 1  # one gap per take border
    for start, end in zip(starts, ends, strict=True):
        take = played[(played >= start - period) & (played < end + period)]
        assert take[0] - start < period and 0 <= take[-1] - end < period
        assert len(take) >= 2 * (end - start) / 1e9 * 30 - 1


def test_the_bags_own_rate_plays_its_own_poses(tmp_path: Path) -> None:
    played = resample_bag(BAG, tmp_path / "bag30", 30.0)
    assert played == _bag_head_stamps(BAG)
