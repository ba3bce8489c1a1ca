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


def test_live_rows_compare_the_two_decodings(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_windows(tmp_path / "val.npz", 3, 0)
    main(["--model", str(MODEL), "--data", str(data), "--threads", "1", "--runs", "2",
          "--warmup", "1", "--steps", "--samples", "--guidance", "--live-samples", "2",
          "--live-decode", "expected", "draws", "--out", str(tmp_path / "b.json")])  # fmt: skip
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = last["live_table"]
    assert [(r["samples"], r["decode_expected"]) for r in rows] == [(2, True), (2, False)]
    assert rows[0]["mpjpe_cm"] != rows[1]["mpjpe_cm"]


def test_live_rows_with_and_without_the_refiner(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = write_windows(tmp_path / "val.npz", 3, 0)
    main(["--model", str(MODEL), "--data", str(data), "--threads", "1", "--runs", "2",
          "--warmup", "1", "--steps", "--samples", "--guidance", "--live-samples", "2",
          "--live-refine", "off", "on", "--out", str(tmp_path / "r.json")])  # fmt: skip
    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["live_table"]
    assert [(r["samples"], r["refine"]) for r in rows] == [(2, False), (2, True)]
    assert rows[0]["mpjpe_cm"] != rows[1]["mpjpe_cm"]
