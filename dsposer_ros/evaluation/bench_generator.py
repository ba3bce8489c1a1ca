"""Speed and accuracy of the body generator (a benchmark, not a test).

    dsposer bench-generator --model models/body_generator --data out/generator/val.npz \
        --out models/body_generator/bench_generator.json

1. Latency of one window (B = 1) at the model's default settings, onnxruntime on --threads
   threads, everything the node runs per window: conditions, the denoiser steps, the VQ-VAE
   decoder, FK and assembly. p50 / p90 / p99 / mean in ms; for the whole window (offline) and for
   the newest two frames (what a live stream decodes).
2. The steps-vs-accuracy table (DSPoser Table 10): for each --steps x --samples, the MPJPE (cm)
   (with MPJVE and jitter inside the window) of the generated bodies on the windows of --data
   (imputed hands as the generator was trained on; each window's own bone offsets) and the
   one-window p50 latency of that setting.
3. Guidance table at the default steps / samples: every guidance mode with aleatoric U, the sample
   mode with each uncertainty type, and head only.
4. Continuity: consecutive windows of one take (--continuity-shift frames apart: the file's
   stride) generated afresh and with the previous window's context; how far they disagree on the
   frames they share.
5. The live graph's generator (config/live.yaml's options) for each --live-samples (and each
   --live-decode): latency of a live window (newest two frames) and the accuracy of whole windows.
Prints the tables, then one JSON line (also written to --out).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from dsposer_ros.evaluation import body_metrics as metrics
from dsposer_ros.evaluation.body_live import live_settings
from dsposer_ros.inference.body_generator import generator_options, load_body_generator
from dsposer_ros.inference.imputer import ImputedHands

KEYS = ("head", "mean", "aleatoric", "epistemic", "visible", "offsets", "joints")


def load_val(path: Path, windows: int | None) -> dict[str, np.ndarray]:
    """The windows of the file, or `windows` of them evenly spread over it (all takes seen)."""
    with np.load(path, allow_pickle=False) as f:
        total = len(f["head"])
        n = total if windows is None else min(windows, total)
        idx = np.linspace(0, total - 1, n).round().astype(int)
        return {k: f[k][idx] for k in KEYS}


def _imputed(data: dict, sl: slice) -> ImputedHands:
    return ImputedHands(data["mean"][sl], data["aleatoric"][sl], data["epistemic"][sl],
                        data["visible"][sl])  # fmt: skip


def latency(gen, data: dict, runs: int, warmup: int, newest: int | None = None) -> dict[str, float]:
    """newest: bodies of that many newest frames only (None: the whole window)."""
    sl = slice(0, 1)
    head, imputed, off = data["head"][sl], _imputed(data, sl), data["offsets"][sl]
    rng = np.random.default_rng(0)
    for _ in range(warmup):
        gen.generate(head, imputed, off, rng, newest=newest)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        gen.generate(head, imputed, off, rng, newest=newest)
        times.append(time.perf_counter() - t0)
    a = 1e3 * np.asarray(times)
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p90_ms": float(np.percentile(a, 90)),
        "p99_ms": float(np.percentile(a, 99)),
        "mean_ms": float(a.mean()),
        "runs": runs,
    }


def accuracy(gen, data: dict, batch: int = 128, seed: int = 0) -> dict[str, float]:
    """Mean over windows of MPJPE (cm), MPJVE (cm/s) and jitter (10^2 m/s^3, with the truth's)."""
    rng = np.random.default_rng(seed)
    fps = float(gen.meta.get("fps", 30.0))
    parts: dict[str, list[np.ndarray]] = {"mpjpe_cm": [], "mpjve_cm_s": [], "jitter": []}
    for i in range(0, len(data["head"]), batch):
        sl = slice(i, i + batch)
        out = gen.generate(data["head"][sl], _imputed(data, sl), data["offsets"][sl], rng)
        true = data["joints"][sl].astype(np.float64)
        parts["mpjpe_cm"].append(metrics.mpjpe_cm(out.joints_m, true))
        parts["mpjve_cm_s"].append(metrics.mpjve_cm_s(out.joints_m, true, fps))
        parts["jitter"].append(metrics.jitter(out.joints_m, fps))
    res = {k: float(np.concatenate(v).mean()) for k, v in parts.items()}
    res["jitter_gt"] = float(metrics.jitter(data["joints"].astype(np.float64), fps).mean())
    return res


def continuity(gen, path: Path, shift: int, pairs: int = 200) -> dict | None:
    """How far consecutive windows (same take, `shift` frames apart) disagree on the frames they
    share, generated afresh and with the first window's context (cm, mean over joints, frames and
    pairs; also at the newest shared frame). None if the file has no such pairs."""
    with np.load(path, allow_pickle=False) as f:
        take = f["take"]
        first = np.flatnonzero(take[:-1] == take[1:])
        first = first[:: max(1, len(first) // pairs)][:pairs]
        both = np.concatenate([first, first + 1])
        data = {k: f[k][both] for k in KEYS}
    n, keep = len(first), gen.window - shift
    truth = data["joints"].astype(np.float64)
    if n == 0 or keep <= 0 or np.abs(truth[:n, shift:] - truth[n:, :keep]).max() > 0.01:
        return None  # windows not `shift` apart
    res: dict = {"shift": shift, "pairs": int(n)}
    for name, reuse in (("fresh", False), ("context", True)):
        rng = np.random.default_rng(0)
        a = gen.generate(data["head"][:n], _imputed(data, slice(0, n)), data["offsets"][:n], rng)
        b = gen.generate(data["head"][n:], _imputed(data, slice(n, 2 * n)), data["offsets"][n:],
                         rng, a.context if reuse else None, shift)  # fmt: skip
        d = np.linalg.norm(a.joints_m[:, shift:] - b.joints_m[:, :keep], axis=-1)
        res[f"{name}_shared_cm"] = float(100 * d.mean())
        res[f"{name}_newest_shared_cm"] = float(100 * d[:, -1].mean())
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Benchmark the body generator (latency, accuracy).")
    p.add_argument("--model", type=Path, default=Path("models/body_generator"))
    p.add_argument("--data", type=Path, required=True, help="windows (.npz, generator_data)")
    p.add_argument("--windows", type=int, default=None, help="this many, evenly spread")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=300)
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--steps", type=int, nargs="*", default=[1, 2, 4, 8, 16, 100])
    p.add_argument("--samples", type=int, nargs="*", default=[1, 4], help="none: no table")
    p.add_argument(
        "--guidance",
        nargs="*",
        default=["mean", "sample", "dropout", "embedding", "sample:epistemic", "sample:total",
                 "head_only"],
        help="guidance[:uncertainty] rows (default uncertainty aleatoric); none: no table",
    )  # fmt: skip
    p.add_argument("--table-runs", type=int, default=40, help="latency runs per table row")
    p.add_argument("--continuity-shift", type=int, default=20, help="the file's window stride")
    p.add_argument("--live-samples", type=int, nargs="*", default=[4, 8, 16],
                   help="samples of the live.yaml generator rows; none: no rows")  # fmt: skip
    p.add_argument("--live-decode", nargs="*", choices=("expected", "draws"), default=None,
                   help="live rows with the body decoded from the expected codes and / or as the "
                        "mean of the draws (default: as live.yaml)")  # fmt: skip
    p.add_argument("--live-refine", nargs="*", choices=("off", "on"), default=None,
                   help="live rows without / with the body refiner, interleaved (default: "
                   "live.yaml's)")  # fmt: skip
    p.add_argument("--out", type=Path, default=Path("bench_generator.json"))
    args = p.parse_args(argv)
    data = load_val(args.data, args.windows)
    gen = load_body_generator(args.model, threads=args.threads)
    defaults = dict(gen.meta["defaults"])
    report: dict = {
        "model": str(args.model),
        "data": str(args.data),
        "windows": len(data["head"]),
        "threads": args.threads,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "defaults": defaults,
        "default_latency": latency(gen, data, args.runs, args.warmup),
        # live (a window per frame) the stream needs the newest frame and the one before
        "default_latency_live": latency(gen, data, args.runs, args.warmup, newest=2),
        "default_accuracy": accuracy(gen, data),
    }
    print(f"defaults {defaults}: {report['default_latency']}, {report['default_accuracy']}")
    print(f"live (newest 2 frames decoded): {report['default_latency_live']}")
    rows = []
    for samples in args.samples:
        for steps in args.steps:
            g = load_body_generator(args.model, threads=args.threads, steps=steps, samples=samples)
            row = {
                "steps": steps,
                "samples": samples,
                **accuracy(g, data),
                "p50_ms": latency(g, data, args.table_runs, 5)["p50_ms"],
            }
            rows.append(row)
            print(f"| {steps} | {samples} | {row['mpjpe_cm']:.2f} | {row['mpjve_cm_s']:.2f} | "
                  f"{row['jitter']:.2f} | {row['p50_ms']:.1f} |")  # fmt: skip
    report["steps_table"] = rows
    guidance_rows = []
    for item in args.guidance:
        mode, _, kind = item.partition(":")
        kind = kind or "aleatoric"
        g = load_body_generator(args.model, threads=args.threads, guidance=mode, uncertainty=kind)
        row = {"guidance": mode, "uncertainty": kind, **accuracy(g, data)}
        guidance_rows.append(row)
        print(f"| {mode} | {kind} | {row['mpjpe_cm']:.2f} | {row['jitter']:.2f} |")
    report["guidance_table"] = guidance_rows
    report["continuity"] = continuity(gen, args.data, args.continuity_shift)
    print(f"continuity: {report['continuity']}")
    live = generator_options(live_settings())
    report["live_options"], report["live_table"] = live, []
    decodes = [d == "expected" for d in args.live_decode] if args.live_decode else [None]
    refines = [r == "on" for r in args.live_refine] if args.live_refine else [None]
    # interleaved, so the settings compared see the same machine
    for samples, expected, refine in itertools.product(args.live_samples, decodes, refines):
        opts = {**live, "samples": samples}
        if expected is not None:
            opts["decode_expected"] = expected
        if refine is not None:
            opts["refine"] = refine
        g = load_body_generator(args.model, threads=args.threads, **opts)
        row = {"samples": samples, "decode_expected": bool(opts.get("decode_expected")),
               "refine": bool(getattr(g, "refine", False)), **accuracy(g, data),
               "live_latency": latency(g, data, args.runs, args.warmup, newest=2)}  # fmt: skip
        report["live_table"].append(row)
        lat = row["live_latency"]
        print(f"live.yaml {live}, here {samples} samples, decode_expected "
              f"{row['decode_expected']}, refine {row['refine']}: MPJPE {row['mpjpe_cm']:.2f}, "
              f"jitter {row['jitter']:.2f}, p50 {lat['p50_ms']:.1f} / p99 "
              f"{lat['p99_ms']:.1f} ms")  # fmt: skip
    line = json.dumps(report)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(line + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    main()
