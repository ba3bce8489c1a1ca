"""`python -m dsposer_ros.evaluation.bench_body_stream`: the body generator node's streaming code
(inference/body_stream.py) on a bag's head poses and the imputer's windows, no ROS: border jumps
with and without blending, generation time per window, MPJPE of the published stream against
/ground_truth/body, and the jitter of the published stream against the ground truth's, with and
without the node's output smoothing (a One Euro filter: --smoothing MIN_CUTOFF_HZ:BETA, or off).
A benchmark, not a test; prints a table and a JSON line last.

Inputs as the node gets them: head poses at the bag's rate (or 60 Hz with one between each two),
windows from SlidingWindow + the committed imputer on the bag's simulated-FoV hands (/hands/device),
every `stride` frames.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsposer_ros.bags.io import BagReader
from dsposer_ros.evaluation.body_replay_report import body_metrics
from dsposer_ros.inference.body_generator import default_offsets, load_body_generator
from dsposer_ros.inference.body_stream import BodyEvents, BodyStream, HeadPose, ImputedWindow
from dsposer_ros.inference.frame_sync import Frame, SlidingWindow
from dsposer_ros.inference.imputer import HandTrajectoryImputer
from dsposer_ros.resources import find_resource
from dsposer_ros.ros.conversions import hand_observations_to_numpy, pose_to_numpy, stamp_ns
from dsposer_ros.signals.one_euro import OneEuroFilter, parse_one_euro


@dataclass
class StreamInputs:
    heads: list[HeadPose]  # stamp order
    windows: dict[int, ImputedWindow]  # index in heads after which each window comes
    ground_truth: dict[int, np.ndarray]  # head stamp -> (22, 3) joints
    representation: str
    dimension_names: tuple[str, ...]
    ensemble_size: int


def stream_inputs(
    bag: Path, frames: int | None = None, head_rate_hz: int = 30, stride: int = 20,
    imputer_dir: Path | None = None, min_frames: int = 10, max_gap_s: float = 0.5,
    restarts: Collection[int] = (),
) -> StreamInputs:  # fmt: skip
    """A bag's head poses and the imputed windows for them (head_rate_hz 60 or 90: one or two
    poses evenly between each two frames, the windows on the bag's frames). As the imputation
    node, a gap
    longer than `max_gap_s` between takes starts the window afresh, and a window is due once
    `min_frames` frames exist (config/imputation.yaml). At the bag frames in `restarts` the
    window starts afresh too, the head stream going on (as if the imputer had just started)."""
    if head_rate_hz % 30 or head_rate_hz <= 0:
        raise ValueError(f"head_rate_hz must be a multiple of the bags' 30 Hz, got {head_rate_hz}")
    between = head_rate_hz // 30 - 1  # head poses between two bag frames
    imputer = HandTrajectoryImputer.from_directory(
        imputer_dir or find_resource("models/hand_imputer"), threads=1
    )
    d = imputer.hand_dimensions
    poses, hands, truth = [], [], {}
    with BagReader(bag) as reader:
        for m, msg in reader.decoded(["/hmd/pose", "/hands/device", "/ground_truth/body"]):
            if m.topic == "/hmd/pose":
                poses.append(HeadPose(stamp_ns(msg.header.stamp), *pose_to_numpy(msg.pose)))
            elif m.topic == "/hands/device":
                hands.append(hand_observations_to_numpy(msg, d)[:2])
            else:
                truth[stamp_ns(msg.header.stamp)] = np.array(
                    [pose_to_numpy(p)[0] for p in msg.poses]
                )
    poses, hands = poses[:frames], hands[:frames]
    sliding = SlidingWindow(imputer.window, stride, d, min(min_frames, imputer.window))
    out = StreamInputs([], {}, truth, imputer.hand_representation, imputer.dimension_names,
                       imputer.ensemble_size)  # fmt: skip
    for i, (pose, (visible, vectors)) in enumerate(zip(poses, hands, strict=True)):
        quat = pose.quat_xyzw / np.linalg.norm(pose.quat_xyzw)
        gap = i > 0 and pose.stamp_ns - poses[i - 1].stamp_ns > max_gap_s * 1e9
        if gap or i in restarts:
            sliding.reset()
        for k in range(1, between + 1) if i > 0 and not gap else ():
            prev, f = poses[i - 1], k / (between + 1)
            q = (1 - f) * prev.quat_xyzw + f * (quat if np.dot(prev.quat_xyzw, quat) >= 0
                                                else -quat)  # fmt: skip
            out.heads.append(HeadPose(
                prev.stamp_ns + round(f * (pose.stamp_ns - prev.stamp_ns)),
                (1 - f) * prev.position + f * pose.position, q / np.linalg.norm(q),
            ))  # fmt: skip
        out.heads.append(HeadPose(pose.stamp_ns, pose.position, quat))
        sliding.push(Frame(pose.stamp_ns, pose.position, quat, vectors, visible))
        if sliding.due():
            stamps, head, hand_in, vis = sliding.arrays()
            out.windows[len(out.heads) - 1] = ImputedWindow(
                stamps, imputer.impute(head, hand_in, vis)
            )
    return out  # fmt: skip


def run_stream(
    stream: BodyStream, inputs: StreamInputs, drops: Counter | None = None,
    supersede: float = 0.0, delay_ms: float = 0.0,
) -> tuple[list, list[float]]:  # fmt: skip
    """The stream's bodies and generation times; its drops counted by reason into `drops` (a
    window that fails is dropped and later head poses wait for another: figures that look
    better with drops are not figures of the setting). `supersede`: this share of the windows
    (at random, seeded) never reaches the stream, as when a newer one replaces it in a queue of
    one (the live node's window_queue_depth). `delay_ms`: each window reaches the stream this
    long (in head-stamp time) after its newest frame, as the imputer's and generator's latency
    delays it in the graph; head poses go on arriving meanwhile."""
    bodies, seconds = [], []
    skip = np.random.default_rng(1).random(len(inputs.heads)) < supersede
    delay_ns = round(delay_ms * 1e6)
    waiting: list[ImputedWindow] = []

    def take(events: BodyEvents) -> None:
        nonlocal bodies, seconds
        bodies += events.bodies
        seconds += events.generation_s
        if drops is not None:
            drops.update(events.drops)

    def deliver_due(now_ns: int) -> None:
        while waiting and int(waiting[0].stamps_ns[-1]) + delay_ns <= now_ns:
            take(stream.add_window(waiting.pop(0)))

    for i, pose in enumerate(inputs.heads):
        deliver_due(pose.stamp_ns)  # windows that arrived before this head pose
        take(stream.add_head(pose))
        if i in inputs.windows and not skip[i]:
            waiting.append(inputs.windows[i])
        deliver_due(pose.stamp_ns)  # with no delay, a window comes right after its head pose
    for window in waiting:
        take(stream.add_window(window))
    return bodies, seconds


def _stats(values: list[float] | np.ndarray, scale: float) -> dict[str, float]:
    v = scale * np.asarray(values, dtype=np.float64)
    if not v.size:
        return {}
    return {"p50": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def _truth_jumps(inputs: StreamInputs) -> np.ndarray:
    """Largest joint displacement between consecutive ground-truth frames (m), for scale."""
    joints = np.stack([inputs.ground_truth[k] for k in sorted(inputs.ground_truth)])
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(-1)


def parse_smoothing(text: str) -> OneEuroFilter | None:
    """"off" or "MIN_CUTOFF_HZ:BETA[:DERIVATIVE_CUTOFF_HZ]" -> a fresh filter (None for off)."""
    params = parse_one_euro(text)
    return None if params is None else OneEuroFilter(*params)


def stream_quality(bodies: list, inputs: StreamInputs) -> dict:
    """MPJPE, MPJVE and jitter of the published stream (bodies at ground-truth stamps)."""
    scored = sorted((b.stamp_ns, b) for b in bodies if b.stamp_ns in inputs.ground_truth)
    stamps = np.array([s for s, _ in scored], dtype=np.int64)
    r = {"stamps_ns": stamps, "pred": np.stack([b.joints_m for _, b in scored]),
         "truth": np.stack([inputs.ground_truth[s] for s in stamps]),
         "std_m": np.stack([b.position_std_m for _, b in scored]), "bodies": len(bodies),
         "truth_frames": len(inputs.ground_truth), "latency_ms": None}  # fmt: skip
    m = body_metrics(r)
    return {k: m[k] for k in ("mpjpe_cm", "mpjve_cm_s", "jitter", "jitter_ground_truth") if k in m}


def bench(model: Path, bags: list[Path], blends: list[int], stride: int, head_rate_hz: int,
          threads: int, smoothings: list[str] = ("off",), revisions: list[int] = (0,),
          supersedes: list[float] = (0.0,), chain_context: bool = True,
          seeds: int = 1, options: dict | None = None, delays_ms: list[float] = (0.0,),
          carry_aheads: list[float] | None = None) -> dict:  # fmt: skip
    generator = load_body_generator(model, threads=threads, **(options or {}))
    # as config/live.yaml and the offline default
    carry_aheads = carry_aheads or [0.75 if stride == 1 else 0.5]
    offsets = default_offsets(generator.meta)
    inputs = [stream_inputs(b, head_rate_hz=head_rate_hz, stride=stride) for b in bags]
    result: dict = {
        "model": str(model), "kind": generator.kind, "stride": stride,
        "head_rate_hz": head_rate_hz, "bags": [b.name for b in bags],
        "ground_truth_jump_cm": _stats(np.concatenate([_truth_jumps(i) for i in inputs]), 100),
        "chain_context": chain_context, "seeds": seeds, "options": options or {}, "blend": {},
    }  # fmt: skip
    configs = [(b, sm, r, x, d, c) for r in revisions for b in blends for sm in smoothings
               for x in supersedes for d in delays_ms for c in carry_aheads]  # fmt: skip
    for blend, smoothing, revise, supersede, delay, carry_ahead in configs:
        if hasattr(generator, "revise_frames"):
            generator.revise_frames = revise
        border, inside, seconds, errors, answered, heads = [], [], [], [], 0, 0
        quality, drops = [], Counter()
        for inp in inputs:
            per_seed = []
            for seed in range(seeds):  # the generator samples: its draws move the figures
                stream = BodyStream(generator, offsets, blend_frames=blend,
                                    rng=np.random.default_rng(seed), carry_ahead=carry_ahead,
                                    smoothing=parse_smoothing(smoothing),
                                    chain_context=chain_context)  # fmt: skip
                bodies, secs = run_stream(stream, inp, drops, supersede, delay)
                per_seed.append(stream_quality(bodies, inp))
                border += stream.border_jumps_m
                inside += stream.inside_jumps_m
                seconds += secs
                answered += len(bodies)  # bodies, head poses: summed over the draws
                heads += len(inp.heads)
                errors += [
                    np.linalg.norm(b.joints_m - inp.ground_truth[b.stamp_ns], axis=-1).mean()
                    for b in bodies if b.stamp_ns in inp.ground_truth
                ]  # fmt: skip
            quality.append({k: float(np.mean([q[k] for q in per_seed])) for k in per_seed[0]}
                           | {"mpjpe_cm_per_seed": [round(q["mpjpe_cm"], 3) for q in per_seed]})
        key = str(blend) if smoothing == "off" else f"{blend} smoothing {smoothing}"
        key += f" revise {revise}" if len(revisions) > 1 or revise else ""
        key += f" supersede {supersede:g}" if len(supersedes) > 1 or supersede else ""
        key += f" delay {delay:g} ms" if len(delays_ms) > 1 or delay else ""
        key += f" carry_ahead {carry_ahead:g}" if len(carry_aheads) > 1 else ""
        result["blend"][key] = {
            "border_jump_cm": _stats(border, 100), "inside_jump_cm": _stats(inside, 100),
            "generate_ms": _stats(seconds, 1000), "mpjpe_cm": 100 * float(np.mean(errors)),
            "bodies": answered, "head_poses": heads, "drops": dict(drops),
            "delay_ms": delay, "carry_ahead": carry_ahead,
            # per bag: jitter depends on the motion, so the ratio to the truth's is the figure
            "stream": {b.name: q for b, q in zip(bags, quality, strict=True)},
        }  # fmt: skip
    return result


def _options(a: argparse.Namespace) -> dict:
    out: dict = {"guidance": a.guidance} if a.guidance else {}
    if a.samples:
        out["samples"] = a.samples
    if a.expected:
        out["decode_expected"] = True
    if a.refine:
        out["refine"] = True
    return {**out, "coupled_sampling": True} if a.coupled else out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=None, help="generator folder (default: bundled)")
    p.add_argument("--bag", type=Path, action="append", default=None)
    p.add_argument("--blend", type=int, action="append", default=None, help="blend_frames")
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--head-rate", type=int, default=30, choices=(30, 60))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--revise", type=int, action="append", default=None,
                   help="diffusion revise_frames (repeatable; default 0)")
    p.add_argument("--smoothing", action="append", default=None,
                   help='"off" or MIN_CUTOFF_HZ:BETA of the output One Euro filter (repeatable)')
    p.add_argument("--supersede", type=float, action="append", default=None,
                   help="share of windows replaced by the next before the stream (repeatable)")
    p.add_argument("--delay-ms", type=float, action="append", default=None,
                   help="windows reach the stream this long after their newest frame (repeatable)")
    p.add_argument("--carry-ahead", type=float, action="append", default=None,
                   help="BodyStream.carry_ahead in model periods (repeatable; default 0.75 at "
                        "stride 1, else 0.5)")
    p.add_argument("--no-context", action="store_true",
                   help="generate every window afresh (BodyStream.chain_context False)")
    p.add_argument("--seeds", type=int, default=1, help="generator draws per bag (mean)")
    p.add_argument("--guidance", default=None, help="the generator's guidance (default: its own)")
    p.add_argument("--coupled", action="store_true",
                   help="coupled sampling (the body generator's coupled_sampling)")
    p.add_argument("--samples", type=int, default=None,
                   help="samples averaged (default: the model's)")  # fmt: skip
    p.add_argument("--expected", action="store_true",
                   help="publish the expected codes' decoding (decode_expected)")
    p.add_argument("--refine", action="store_true", help="the body refiner on (refine)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    a = p.parse_args(argv)
    model = a.model or find_resource("models/body_generator")
    bags = a.bag or [find_resource("bags/bandai_test_walk"), find_resource("bags/bandai_test_wave")]
    started = time.monotonic()
    result = bench(model, bags, a.blend or [0, 5], a.stride, a.head_rate, a.threads,
                   a.smoothing or ["off"], a.revise or [0], a.supersede or [0.0],
                   not a.no_context, a.seeds, _options(a), a.delay_ms or [0.0],
                   a.carry_ahead)
    result["wall_s"] = round(time.monotonic() - started, 1)
    print(f"{'blend':>5} {'border jump cm p50/p95/max':>28} {'inside jump cm p50/p95/max':>28} "
          f"{'generate ms p50/p95':>20} {'MPJPE cm':>9}  jitter / truth per bag")  # fmt: skip
    for blend, r in result["blend"].items():
        jit = "  ".join(f"{q.get('jitter', float('nan')):.2f}/{q.get('jitter_ground_truth', 0):.2f}"
                        for q in r["stream"].values())
        b, i, g = r["border_jump_cm"], r["inside_jump_cm"], r["generate_ms"]
        fmt = lambda s: "/".join(f"{s.get(k, float('nan')):.2f}" for k in ("p50", "p95", "max"))  # noqa: E731
        print(f"{blend:>5} {fmt(b):>28} {fmt(i):>28} "
              f"{g.get('p50', 0):>9.2f}/{g.get('p95', 0):<9.2f} {r['mpjpe_cm']:>9.2f}  "
              f"{jit}")  # fmt: skip
        if r["drops"]:
            print(f"      dropped: {r['drops']}")
    t = result["ground_truth_jump_cm"]
    print(f"ground truth jump cm p50/p95/max {t['p50']:.2f}/{t['p95']:.2f}/{t['max']:.2f}")
    line = json.dumps(result)
    if a.out:
        a.out.write_text(line + "\n")
    print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
