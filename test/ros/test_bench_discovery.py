"""`python -m dsposer_ros.ros.bench_discovery`: processes that join a running graph get its data,
and the figures land in the JSON (the timings themselves are the benchmark's, not asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from dsposer_ros.dds import loopback_profile


def test_every_fresh_subscriber_gets_the_running_publishers_data(tmp_path: Path) -> None:
    out = tmp_path / "discovery.json"
    subprocess.run(
        [sys.executable, "-m", "dsposer_ros.ros.bench_discovery", "--idle", "1", "--starts", "2",
         "--settle-s", "1", "--cpu-window-s", "1", "--out", str(out)],
        check=True, timeout=120, capture_output=True, text=True,
    )  # fmt: skip
    (case,) = json.loads(out.read_text().splitlines()[-1])["results"]
    assert case["profile"] == loopback_profile() and case["starts"] == 2
    assert case["never"] == 0 and all(w is not None for w in case["first_message_s"])
    assert 0 <= case["first_message_s_p50"] <= case["first_message_s_max"]
    assert case["idle_cpu_share_per_participant"] >= 0
