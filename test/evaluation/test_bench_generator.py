"""bench-generator runs end to end on the committed model and ends with its JSON line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers.generator_windows import write_windows

from dsposer_ros.evaluation.bench_generator import main

MODEL = Path(__file__).resolve().parents[2] / "models" / "body_generator"


def test_bench_prints_and_writes_one_json_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_windows(tmp_path / "val.npz", 3, 0)
    out = tmp_path / "bench.json"
    main(["--model", str(MODEL), "--data", str(data), "--threads", "1", "--runs", "3",
          "--warmup", "1", "--table-runs", "2", "--steps", "1", "2", "--samples", "2",
          "--guidance", "dropout:total", "head_only", "--live-samples", "2", "3",
          "--out", str(out)])  # fmt: skip
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == json.loads(out.read_text())
    assert [(r["steps"], r["samples"]) for r in last["steps_table"]] == [(1, 2), (2, 2)]
    assert [r["guidance"] for r in last["guidance_table"]] == ["dropout", "head_only"]
    assert last["default_latency"]["p50_ms"] > 0 and last["default_accuracy"]["jitter"] > 0
    assert last["default_latency_live"]["runs"] == last["default_latency"]["runs"]
    assert last["continuity"] is None  # synthetic windows are not consecutive
    # config/live.yaml's generator, at each sample count asked for
    assert last["live_options"]["coupled_sampling"] is True
    assert last["live_options"]["decode_expected"] is True
    assert [r["samples"] for r in last["live_table"]] == [2, 3]
    assert all(r["decode_expected"] for r in last["live_table"])
    assert all(r["live_latency"]["p50_ms"] > 0 and r["mpjpe_cm"] > 0 for r in last["live_table"])


@pytest.mark.parametrize(("flag", "values", "key", "expected"), [
    ("--live-decode", ["expected", "draws"], "decode_expected", [True, False]),
    ("--live-refine", ["off", "on"], "refine", [False, True]),
])  # fmt: skip
def test_live_rows_compare_settings_interleaved(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, values: list[str], key: str,
    expected: list[bool],
) -> None:  # fmt: skip
    """The two decodings, or with and without the body refiner: one row each, other bodies."""
    data = write_windows(tmp_path / "val.npz", 3, 0)
    main(["--model", str(MODEL), "--data", str(data), "--threads", "1", "--runs", "2",
          "--warmup", "1", "--steps", "--samples", "--guidance", "--live-samples", "2",
          flag, *values, "--out", str(tmp_path / "b.json")])  # fmt: skip
    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["live_table"]
    assert [(r["samples"], r[key]) for r in rows] == [(2, e) for e in expected]
    assert rows[0]["mpjpe_cm"] != rows[1]["mpjpe_cm"]
