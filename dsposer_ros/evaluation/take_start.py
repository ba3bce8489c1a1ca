"""`python -m dsposer_ros.evaluation.take_start`: what the imputer's `min_frames` costs and buys at
the start of a take in live mode (a benchmark, not a test; no ROS).

After a gap the imputer's window starts afresh and publishes nothing until `min_frames` frames
exist, so the first head poses of every take wait for their body: (min_frames - 1) frames of bag
time plus the compute. A smaller `min_frames` answers them at once, from a window of a frame or
a few. This runs the nodes' code (SlidingWindow, the committed imputer, BodyStream with
config/live.yaml's settings: stride 1, carry-ahead, smoothing, how windows are generated) on
bundled test bags, once per
`min_frames`, and reports per bag and by frames since the start: MPJPE against
/ground_truth/body and the bag time each head pose waited for its body (the compute comes on
top: `dsposer bench-graph`). Starts: each take's own (a gap in the bag) plus, with --every N, a
restart of the imputer's window every N frames with the head stream going on, for more starts
than the bags have takes. Prints a table and a JSON line last.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation.bench_body_stream import StreamInputs, parse_smoothing, stream_inputs
from dsposer_ros.evaluation.body_live import live_settings
from dsposer_ros.inference.body_generator import (
    default_offsets,
    generator_options,
    load_with_options,
)
from dsposer_ros.inference.body_stream import BodyStream
from dsposer_ros.resources import find_resource

BUCKETS = ((0, 5), (5, 10), (10, 20), (20, 10**9))  # frames since the start: [lo, hi)
MAX_GAP_S = 0.5  # config/imputation.yaml


def start_index(inputs: StreamInputs, restarts: set[int]) -> dict[int, int]:
    """Head stamp -> frames since the newest start (a gap or a restart) at or before it."""
    since, last, prev = {}, 0, None
    for i, head in enumerate(inputs.heads):
        if prev is None or head.stamp_ns - prev > MAX_GAP_S * 1e9 or i in restarts:
            last = i
        since[head.stamp_ns] = i - last
        prev = head.stamp_ns
    return since


def run_setting(generator, bags: list[Path], min_frames: int, every: int, seeds: int) -> dict:
    settings = live_settings()
    smoothing = (f"{settings['smoothing_min_cutoff_hz']}:{settings['smoothing_beta']}:"
                 f"{settings['smoothing_derivative_cutoff_hz']}")  # fmt: skip
    result: dict = {"per_bag": {}}
    pooled: dict[str, list] = {"error": [], "wait": [], "since": []}
    for bag in bags:
        frames = _frame_count(bag)
        restarts = set(range(every, frames, every)) if every else set()
        inputs = stream_inputs(bag, stride=1, min_frames=min_frames, restarts=restarts)
        since = start_index(inputs, restarts)
        drops: Counter = Counter()
        error, wait, at = [], [], []
        for seed in range(seeds):  # the generator samples: the same frames under other draws
            _run(generator, inputs, since, settings, smoothing, seed, drops, error, wait, at)
        answered = len(at) // seeds
        result["per_bag"][bag.name] = {
            "starts": sum(1 for v in since.values() if v == 0),
            "frames": len(inputs.ground_truth), "bodies_scored": answered,
            "drops": dict(drops), **_by_bucket(np.array(error), np.array(wait), np.array(at)),
        }  # fmt: skip
        pooled["error"] += error
        pooled["wait"] += wait
        pooled["since"] += at
    result["pooled"] = _by_bucket(*(np.array(pooled[k]) for k in ("error", "wait", "since")))
    return result


def _run(generator, inputs: StreamInputs, since: dict[int, int], settings: dict, smoothing: str,
         seed: int, drops: Counter, error: list, wait: list, at: list) -> None:  # fmt: skip
    stream = BodyStream(
        generator, default_offsets(generator.meta), blend_frames=settings["blend_frames"],
        rng=np.random.default_rng(seed), carry_ahead=settings["carry_ahead"],
        smoothing=parse_smoothing(smoothing), chain_context=settings["chain_context"],
    )  # fmt: skip
    for i, head in enumerate(inputs.heads):
        events = [stream.add_head(head)]
        if i in inputs.windows:
            events.append(stream.add_window(inputs.windows[i]))
        for ev in events:
            drops.update(ev.drops)
            for body in ev.bodies:
                if body.stamp_ns not in inputs.ground_truth:
                    continue
                truth = inputs.ground_truth[body.stamp_ns]
                error.append(float(np.linalg.norm(body.joints_m - truth, axis=-1).mean()))
                wait.append((head.stamp_ns - body.stamp_ns) / 1e6)
                at.append(since[body.stamp_ns])


def _frame_count(bag: Path) -> int:
    from dsposer_ros.bags.io import BagReader

    with BagReader(bag) as reader:
        return sum(1 for _ in reader.messages(["/hmd/pose"]))


def _by_bucket(error: np.ndarray, wait_ms: np.ndarray, since: np.ndarray) -> dict:
    out = {}
    for lo, hi in BUCKETS:
        sel = (since >= lo) & (since < hi)
        name = f"frames {lo}-{hi - 1}" if hi < 10**9 else f"frames {lo}+"
        out[name] = {
            "n": int(sel.sum()),  # bodies x seeds
            "mpjpe_cm": round(100 * float(error[sel].mean()), 2) if sel.any() else None,
            "wait_ms_mean": round(float(wait_ms[sel].mean()), 1) if sel.any() else None,
            "wait_ms_max": round(float(wait_ms[sel].max()), 1) if sel.any() else None,
        }
    out["all"] = {"n": int(error.size), "mpjpe_cm": round(100 * float(error.mean()), 2)}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--min-frames", type=int, nargs="+", default=[1, 3, 5, 10])
    p.add_argument("--bag", type=Path, action="append", default=None)
    p.add_argument("--every", type=int, default=60,
                   help="also restart the imputer's window every N frames (0: takes only)")
    p.add_argument("--model", type=Path, default=None, help="generator folder (default: bundled)")
    p.add_argument("--seeds", type=int, default=3, help="generator draws per setting")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    bags = a.bag or [find_resource(f"bags/{n}")
                     for n in ("bandai_demo_hands", "bandai_test_walk", "bandai_test_wave")]
    generator, _ = load_with_options(a.model or find_resource("models/body_generator"),
                                     a.threads, generator_options(live_settings()))  # fmt: skip
    started = time.monotonic()
    report = {"benchmark": "take_start", "every": a.every, "seeds": a.seeds,
              "bags": [b.name for b in bags],
              "settings": {}}  # fmt: skip
    for m in a.min_frames:
        report["settings"][str(m)] = run_setting(generator, bags, m, a.every, a.seeds)
    report["wall_s"] = round(time.monotonic() - started, 1)
    names = [f"frames {lo}-{hi - 1}" if hi < 10**9 else f"frames {lo}+" for lo, hi in BUCKETS]
    print(f"{'min_frames':>10}  " + "  ".join(f"{n:>22}" for n in names) + "       all")
    print(f"{'':>10}  " + "  ".join(f"{'MPJPE cm / wait ms':>22}" for _ in names))
    for m, r in report["settings"].items():
        cells = []
        for n in names:
            c = r["pooled"][n]
            cells.append(f"{c['mpjpe_cm']:>8.2f} / {c['wait_ms_mean']:>5.1f} (n {c['n']})"
                         if c["n"] else f"{'-':>22}")
        print(f"{m:>10}  " + "  ".join(f"{c:>22}" for c in cells)
              + f"  {r['pooled']['all']['mpjpe_cm']:>8.2f}")
    line = json.dumps(report)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1) + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
