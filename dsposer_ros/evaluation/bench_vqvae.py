"""Latency of the body VQ-VAE graphs for one window (a benchmark, not a test).

    python -m dsposer_ros.evaluation.bench_vqvae --model models/body_vqvae --out bench.json

Times, after warm-up, with onnxruntime on --threads intra-op threads: the decoder graph (codes ->
body vectors, what the diffusion node runs per window), the encoder graph, and the numpy FK that
turns decoded body vectors into world joints (body_repr.decode_body). Prints p50/p90/p99/mean in
milliseconds and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dsposer_ros.data.body_repr import BODY_DIM, decode_body
from dsposer_ros.evaluation.body_reconstruction import OnnxBodyCodec
from dsposer_ros.inference.hand_window import CanonicalFrame


def _stats_ms(times_s: list[float]) -> dict[str, float]:
    a = 1e3 * np.asarray(times_s)
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p90_ms": float(np.percentile(a, 90)),
        "p99_ms": float(np.percentile(a, 99)),
        "mean_ms": float(a.mean()),
        "runs": int(a.size),
    }


def _time(fn: Callable[[], object], runs: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return _stats_ms(times)


def bench(codec: OnnxBodyCodec, runs: int, warmup: int) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(0)
    tokens, size = int(codec.meta["tokens"]), int(codec.meta["codebook_size"])
    codes = rng.integers(0, size, (1, tokens), dtype=np.int64)
    body = codec.decode(codes)
    offsets = rng.normal(0, 0.1, (1, 22, 3))
    frame = CanonicalFrame(origin_m=np.zeros((1, 3)), yaw_rad=np.zeros(1))
    head = np.zeros((1, codec.window, 3))
    return {
        "decoder": _time(lambda: codec.decode(codes), runs, warmup),
        "encoder": _time(lambda: codec.encode(body), runs, warmup),
        "fk_numpy": _time(lambda: decode_body(body, offsets, frame, head), runs, warmup),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Benchmark the body VQ-VAE graphs (one window).")
    p.add_argument("--model", type=Path, default=Path("models/body_vqvae"))
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=500)
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--out", type=Path, default=Path("bench_vqvae.json"))
    args = p.parse_args(argv)
    codec = OnnxBodyCodec(args.model, threads=args.threads)
    res = bench(codec, args.runs, args.warmup)
    report = {
        "model": str(args.model),
        "threads": args.threads,
        "window": codec.window,
        "body_dim": BODY_DIM,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        **res,
    }
    for name, r in res.items():
        print(
            f"{name:>9}: p50 {r['p50_ms']:.2f} ms  p99 {r['p99_ms']:.2f} ms  "
            f"mean {r['mean_ms']:.2f} ms over {r['runs']} runs"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    main()
