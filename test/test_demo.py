"""`dsposer demo` on a bundled test bag: the whole chain across processes, results on disk."""

from __future__ import annotations

import json
from pathlib import Path

from dsposer_ros.demo import run_demo
from dsposer_ros.resources import find_resource


def test_demo_replays_a_bundled_bag_through_the_graph(tmp_path: Path) -> None:
    bag = find_resource("bags/bandai_test_wave")
    summary = run_demo(bag=bag, out_dir=tmp_path, rate=1.0)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert (tmp_path / "hands.png").stat().st_size > 10_000
    assert "imputed error" in summary and (tmp_path / "summary.md").exists()
    # 198 frames at stride 20: every frame after the first partial window has an imputation.
    assert metrics["frames"] == 198
    assert metrics["windows_published"] >= 9
    assert metrics["frames_with_imputation"] >= 180
    for hand in ("left", "right"):
        entry = metrics[hand]
        assert entry["invisible_frames_scored"] > 50
        # Real motion, real model: far better than nothing, not a number tuned to this bag.
        assert 0 < entry["imputed_error_cm"] < 40
        assert 0.5 < entry["coverage_2sigma"] <= 1.0
    levels = {name: d["level"] for name, d in metrics["diagnostics"].items()}
    assert set(levels) >= {"/bag_player", "/hand_detection", "/imputation", "/bag_recorder"}
    assert all(level == 0 for level in levels.values()), metrics["diagnostics"]
    assert (tmp_path / "recorded" / "metadata.yaml").exists()


def test_demo_in_video_mode_on_the_egocentric_bag(tmp_path: Path) -> None:
    bag = find_resource("bags/bandai_test_egocentric")
    run_demo(bag=bag, out_dir=tmp_path, rate=0.5, mode="video")
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["frames"] == 221 and metrics["windows_published"] >= 10
    # Hands found in the composited pixels drive the imputation (see the end-to-end video test
    # for detection accuracy; here the chain only has to carry them through).
    assert 0.3 < metrics["left"]["visible_share"] < 0.9
    assert 0.3 < metrics["right"]["visible_share"] < 0.95
    levels = [d["level"] for d in metrics["diagnostics"].values()]
    assert levels and all(level == 0 for level in levels), metrics["diagnostics"]
