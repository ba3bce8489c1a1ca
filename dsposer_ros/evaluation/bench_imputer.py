"""Latency of the whole imputer ensemble for one window (a benchmark, not a test).

    python -m dsposer_ros.evaluation.bench_imputer --model models/hand_imputer --out bench.json

Times (1) the ONNX session alone and (2) HandTrajectoryImputer.impute (numpy pre/post-processing
included) for one window with every ensemble member, onnxruntime with --threads intra-op threads,
after warm-up; prints and writes p50/p90/p99/mean in milliseconds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from dsposer_ros.inference.imputer import HandTrajectoryImputer


def _stats_ms(times_s: list[float]) -> dict[str, float]:
    a = 1e3 * np.asarray(times_s)
    return {"p50_ms": float(np.percentile(a, 50)), "p90_ms": float(np.percentile(a, 90)),
            "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean()),
            "runs": int(a.size)}


def synthetic_window(imp: HandTrajectoryImputer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plausible window: head at 1.6 m walking forward (+x, facing +x), hands hanging beside
    it, the right hand raised in front of the face (so inside the 90 deg cone) for 5 frames."""
    t = imp.window
    head = np.zeros((t, 18))
    head[:, 0], head[:, 4] = 1.0, 1.0  # identity rotation, 6D
    head[:, 6], head[:, 10] = 1.0, 1.0  # identity rotational velocity
    head[:, 12] = np.arange(t) * 0.03
    head[:, 14] = 1.6
    head[:, 15] = 0.03
    hands = np.zeros((t, 2, imp.hand_dimensions))
    hands[:, :, :3] = head[:, None, 12:15] + np.array([[0.3, 0.2, -0.5], [0.3, -0.2, -0.5]])
    if imp.hand_dimensions == 9:
        hands[:, :, 3], hands[:, :, 7] = 1.0, 1.0
    vis = np.zeros((t, 2), bool)
    vis[t // 2: t // 2 + 5, 1] = True  # right hand raised into the field of view for 5 frames
    hands[vis[:, 1], 1, :3] = head[vis[:, 1], 12:15] + np.array([0.45, -0.15, -0.15])
    return head, hands, vis


def bench(imp: HandTrajectoryImputer, runs: int, warmup: int) -> dict[str, dict[str, float]]:
    head, hands, vis = synthetic_window(imp)
    feed, _ = imp.model_feed(head[None], hands[None], vis[None])
    res = {}
    cases = [("onnx_session", lambda: imp.session.run(None, feed)),
             ("impute", lambda: imp.impute(head, hands, vis))]
    if imp.blend is not None and imp.blend.check_prior_runs is not None:
        # seen twice: the observation check hides the second run and runs the model again
        vis2 = vis.copy()
        vis2[4:8, 1] = True
        hands2 = hands.copy()
        hands2[4:8, 1, :3] = head[4:8, 12:15] + np.array([0.45, -0.15, -0.15])
        cases.append(("impute_seen_twice", lambda: imp.impute(head, hands2, vis2)))
    if imp.head_blend is not None:  # what the opt-in blend costs (the left hand is never seen)
        cases.append(("impute_without_head_blend",
                      lambda: imp.impute(head, hands, vis, head_blend=False)))
    for name, fn in cases:
        for _ in range(warmup):
            fn()
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        res[name] = _stats_ms(times)
    return res


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Benchmark the hand imputer ensemble (one window).")
    p.add_argument("--model", type=Path, default=Path("models/hand_imputer"))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=500)
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--out", type=Path, default=Path("bench_imputer.json"))
    p.add_argument("--head-blend", action="store_true",
                   help="with the model's head-regressor blend (opt-in)")
    args = p.parse_args(argv)
    imp = HandTrajectoryImputer.from_directory(args.model, threads=args.threads,
                                               head_blend=args.head_blend)
    res = bench(imp, args.runs, args.warmup)
    report = {"model": str(args.model), "threads": args.threads, "window": imp.window,
              "ensemble_size": imp.ensemble_size, "cpu": platform.processor() or platform.machine(),
              "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], **res}
    report["head_regressor_blend"] = imp.head_blend is not None
    for name, r in res.items():
        print(f"{name:>13}: p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  "
              f"mean {r['mean_ms']:.2f} ms over {r['runs']} runs")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
