"""Live rows of the body evaluation: what the live graph publishes, scored on the same windows.

Offline (the paper's setting) a window of 40 frames is generated every 20 frames and each frame's
body comes from a window that also saw up to 39 frames after it. Live (config/live.yaml) the
imputer runs for every new frame on the window ending there, the generator makes that window
(afresh, or with the previous window's codes kept: context, shift 1) and publishes its newest
frame, smoothed by the One Euro filter relative to the head joint; so every body has seen no
future frame. These rows run that: per contiguous run of test windows (one take, or part of one),
the frames are stitched back into a sequence, every frame gets the window ending at it (imputed
on that window alone, causally), windows are generated in order (all sequences in lockstep, one
batch per step), and the stream is cut back into the evaluation's windows and scored like every
other row. The first window of a sequence answers all its frames at once (as the node does after
a start). Random-span regimes draw their spans over the whole sequence, not per window.

Rows: dsposer_live (the main generator as config/live.yaml sets it: chain_context, guidance,
coupled_sampling), regression_live (the regressor); on request, fixed settings to compare with:
dsposer_live_chained (every window given the previous one's codes, the model's own guidance and
independent draws: the node's defaults), dsposer_live_afresh (no window given the previous
one's codes: `chain_context: false`) and dsposer_live_coupled (afresh, mean guidance, coupled
sampling: `chain_context: false`, `guidance: mean`, `coupled_sampling: true`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml
from tqdm import tqdm

from dsposer_ros import skeleton
from dsposer_ros.evaluation.body_metrics import window_metrics
from dsposer_ros.evaluation.generalisation import EvalWindows, regime_visibility, run_imputer
from dsposer_ros.geometry import rot6d_to_matrix
from dsposer_ros.inference.body_generator import BodyWindowGenerator, generator_options
from dsposer_ros.inference.imputer import ImputedHands
from dsposer_ros.resources import find_resource
from dsposer_ros.signals.one_euro import NODE_DERIVATIVE_CUTOFF_HZ, OneEuroFilter

LIVE_ROWS: Final = ("dsposer_live", "regression_live")
ALL_LIVE_ROWS: Final = (*LIVE_ROWS, "dsposer_live_chained", "dsposer_live_afresh",
                        "dsposer_live_coupled", "dsposer_live_coupled8",
                        "dsposer_live_coupled16", "dsposer_live_expected4",
                        "dsposer_live_expected16", "dsposer_live_refined")  # fmt: skip


def _live_params(path: Path | None = None) -> dict[str, Any]:
    path = path or find_resource("config/live.yaml")
    return yaml.safe_load(path.read_text())["body_generator"]["ros__parameters"]


def live_settings() -> dict[str, Any]:
    """The body generator's settings in live mode: config/body_generator.yaml under live.yaml."""
    base = yaml.safe_load(find_resource("config/body_generator.yaml").read_text())
    params = dict(base["/**"]["ros__parameters"])
    params.update(_live_params())
    return params


def live_smoothing(path: Path | None = None) -> tuple[float, float, float] | None:
    """The body generator's smoothing in config/live.yaml (min cutoff Hz, beta, derivative
    cutoff Hz; None where it is off): the live rows score what the live graph is configured to
    publish, read from the same file, not a copy."""
    params = _live_params(path)
    cutoff = float(params.get("smoothing_min_cutoff_hz", 0.0))
    if cutoff <= 0:
        return None
    beta = float(params.get("smoothing_beta", 2.0))
    derivative = params.get("smoothing_derivative_cutoff_hz", NODE_DERIVATIVE_CUTOFF_HZ)
    return (cutoff, beta, float(derivative))


def live_generation(path: Path | None = None) -> tuple[bool, dict[str, Any]]:
    """How config/live.yaml has the body generator make its windows: whether each is given the
    previous one's codes (chain_context) and the generator options it sets, mapped as the node
    maps them (inference.body_generator.generator_options; the model's own where it leaves
    them empty, off or 0)."""
    params = _live_params(path)
    return bool(params.get("chain_context", True)), generator_options(params)


LIVE_SMOOTHING: Final = live_smoothing()
# Per row: (chain the windows' codes, generator attributes set for that row). dsposer_live is
# what config/live.yaml configures; the others are fixed settings to compare it with.
ROW_SETTINGS: Final = {
    "dsposer_live": live_generation(),
    "dsposer_live_chained": (True, {}),
    "dsposer_live_afresh": (False, {}),
    "dsposer_live_coupled": (False, {"guidance": "mean", "coupled_sampling": True}),
    # the same with more samples: they share the denoiser run, only their decoding costs
    **{f"dsposer_live_coupled{n}": (False, {"guidance": "mean", "coupled_sampling": True,
                                            "samples": n}) for n in (8, 16)},
    # the published body decoded from the expected codes (4 draws left for the spread)
    **{f"dsposer_live_expected{n}": (False, {"guidance": "mean", "coupled_sampling": True,
                                             "decode_expected": True, "samples": n})
       for n in (4, 16)},
    # live.yaml's generation with the body refiner (inference/diffusion_generator.py, refine)
    "dsposer_live_refined": (live_generation()[0], {**live_generation()[1], "refine": True}),
}
_FIELDS: Final = ("mean", "aleatoric", "epistemic", "observed")


def contiguous_runs(head: np.ndarray, take: np.ndarray, stride: int) -> list[np.ndarray]:
    """Index runs of consecutive windows that continue each other (same take, the next window
    starts `stride` frames later: the overlapping frames are equal)."""
    t = head.shape[1]
    runs: list[list[int]] = []
    for i in range(len(head)):
        follows = (
            runs
            and 0 < stride < t
            and take[i] == take[runs[-1][-1]]
            and np.array_equal(head[runs[-1][-1], stride:], head[i, : t - stride])
        )
        if follows:
            runs[-1].append(i)
        else:
            runs.append([i])
    return [np.asarray(r) for r in runs]


def stitch(x: np.ndarray, run: np.ndarray, stride: int) -> np.ndarray:
    """The frames (L, ...) of a run of windows x[run] (each (T, ...))."""
    parts = [x[i, :stride] for i in run[:-1]] + [x[run[-1]]]
    return np.concatenate(parts)


def cut(seq: np.ndarray, n: int, stride: int, t: int) -> np.ndarray:
    """Inverse of stitch: n windows (n, T, ...) of a sequence."""
    return np.stack([seq[k * stride : k * stride + t] for k in range(n)])


@dataclass
class LiveSequence:
    head: np.ndarray  # (L, 18)
    hands: np.ndarray  # (L, 2, 9)
    head_pose: np.ndarray  # (L, 7)
    offsets_m: np.ndarray  # (22, 3)
    vis: np.ndarray | None = None  # (L, 2)
    imputed: list[ImputedHands] | None = None  # per live window, (L - T + 1) of (T, 2, D)


def _windows_of(x: np.ndarray, t: int) -> np.ndarray:
    """Every window (L - t + 1, t, ...) of a sequence (a view)."""
    view = np.lib.stride_tricks.sliding_window_view(x, t, axis=0)
    return np.moveaxis(view, -1, 1)


def impute_live(imputer: Any, seq: LiveSequence, t: int) -> list[ImputedHands]:
    """The imputer on every window ending at a frame, each on its own (as live)."""
    assert seq.vis is not None
    head, hands, vis = (_windows_of(a, t) for a in (seq.head, seq.hands, seq.vis))
    out = run_imputer(imputer, np.ascontiguousarray(head), np.ascontiguousarray(hands),
                      np.ascontiguousarray(vis))  # fmt: skip
    return [ImputedHands(*(getattr(out, f)[k] for f in _FIELDS)) for k in range(len(head))]


def _lockstep(n_windows: list[int]) -> Iterator[tuple[int, int]]:
    """(step k, how many sequences are active) with sequences ordered longest first."""
    for k in range(max(n_windows)):
        yield k, sum(1 for n in n_windows if n > k)


def generate_live(
    generator: BodyWindowGenerator, seqs: list[LiveSequence], t: int, rng: np.random.Generator,
    chain: bool = True, desc: str | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joints (L, 22, 3) and rotations (L, 22, 3, 3) of every sequence as the live node makes
    them: window k from window k-1's context (shift 1), its newest frame published; the first
    window answers all its frames. Sequences must be ordered longest first. chain False: no
    window gets the previous one's context (the node's chain_context false). desc: a progress
    bar with this label (the whole test split takes minutes per row)."""
    n_win = [len(s.head) - t + 1 for s in seqs]
    if n_win != sorted(n_win, reverse=True) or min(n_win) < 1:
        raise ValueError("sequences must be at least one window long and ordered longest first")
    joints = [np.zeros((len(s.head), skeleton.NUM_JOINTS, 3)) for s in seqs]
    rots = [np.zeros((len(s.head), skeleton.NUM_JOINTS, 3, 3)) for s in seqs]
    context = None
    steps = tqdm(_lockstep(n_win), total=max(n_win), desc=desc, unit="window", mininterval=10.0,
                 disable=desc is None)
    for k, active in steps:
        group = seqs[:active]
        head = np.stack([s.head[k : k + t] for s in group]).astype(np.float32)
        hands = ImputedHands(*(np.stack([getattr(s.imputed[k], f) for s in group])  # type: ignore[index]
                               for f in _FIELDS))  # fmt: skip
        offsets = np.stack([s.offsets_m for s in group])
        if context is not None and hasattr(context, "codes"):
            context = type(context)(context.codes[:, :active])
        # the first window gives all its frames, every later one its newest (decoded alone)
        newest = None if k == 0 else 1
        shift = 1 if k and chain else 0
        out = generator.generate(head, hands, offsets, rng, context, shift, newest=newest)
        context = out.context if chain else None
        frames = slice(k, k + t) if k == 0 else slice(k + t - 1, k + t)
        for i in range(active):
            joints[i][frames] = out.joints_m[i]
            rots[i][frames] = out.rotations[i]
    return list(zip(joints, rots, strict=True))


def smooth_stream(joints: np.ndarray, fps: float, params: tuple[float, float, float]) -> np.ndarray:
    """The node's One Euro smoothing of joints relative to the head joint (the head stays)."""
    f = OneEuroFilter(*params)
    out = joints.copy()
    period_ns = round(1e9 / fps)
    for i, frame in enumerate(joints):
        head = frame[skeleton.HEAD]
        out[i] = head + f(frame - head, i * period_ns)
    return out


def live_streams(
    models: Any, w: Any, regime: str, stride: int, seed: int, rows: tuple[str, ...] = LIVE_ROWS
) -> tuple[list[np.ndarray], dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """The contiguous runs of w's windows (longest first) and, per live row, the unsmoothed
    stream (joints, rotations) of each run under a regime."""
    t = int(models.generator.window)
    runs = contiguous_runs(w.head, w.take, stride)
    runs.sort(key=len, reverse=True)  # longest first: the lockstep's active set is a prefix
    seqs = []
    for j, run in enumerate(runs):
        seq = LiveSequence(*(stitch(a, run, stride) for a in (w.head, w.hands, w.head_pose)),
                           offsets_m=w.offsets_m[run[0]])  # fmt: skip
        one = EvalWindows(seq.head[None], seq.hands[None], seq.head_pose[None])
        seq.vis = regime_visibility(regime, one, seed=seed + j)[0]
        seq.imputed = impute_live(models.imputer, seq, t)
        seqs.append(seq)
    streams = {row: row_stream(row, models, seqs, t, seed, f"{row} {regime}") for row in rows}
    return runs, streams


def row_stream(
    row: str, models: Any, seqs: list[LiveSequence], t: int, seed: int, desc: str | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """generate_live for one live row: its model, chaining and generator settings (restored
    after)."""
    source = models.regressor if row == "regression_live" else models.generator
    chain, settings = ROW_SETTINGS.get(row, (True, {}))
    # as the node does, a setting the backend lacks is ignored (the regressor has no sampling)
    settings = {k: v for k, v in settings.items() if hasattr(source, k)}
    with _attributes(source, settings):
        return generate_live(source, seqs, t, np.random.default_rng(seed), chain=chain, desc=desc)


@contextmanager
def _attributes(obj: Any, values: dict[str, Any]) -> Iterator[None]:
    """obj's attributes set to values for the block, then restored."""
    before = {k: getattr(obj, k) for k in values}
    try:
        for k, v in values.items():
            setattr(obj, k, v)
        yield
    finally:
        for k, v in before.items():
            setattr(obj, k, v)


def score_live(
    w: Any, runs: list[np.ndarray], streams: list[tuple[np.ndarray, np.ndarray]], stride: int,
    t: int, smoothing: tuple[float, float, float] | None = LIVE_SMOOTHING,
) -> dict[str, np.ndarray]:
    """Per-window metrics (aligned with w's windows) of one row's streams, smoothed."""
    pos = np.zeros_like(w.joints)
    rot = np.zeros((*w.joints.shape[:-1], 3, 3))
    for run, (joints, rotations) in zip(runs, streams, strict=True):
        if smoothing is not None:
            joints = smooth_stream(joints, w.fps, smoothing)
        pos[run] = cut(joints, len(run), stride, t)
        rot[run] = cut(rotations, len(run), stride, t)
    return window_metrics(pos, w.joints, rot, rot6d_to_matrix(w.joint_rot6d), w.fps)


def live_metrics(
    models: Any, w: Any, regime: str, stride: int, seed: int, rows: tuple[str, ...] = LIVE_ROWS,
    smoothing: tuple[float, float, float] | None = LIVE_SMOOTHING,
) -> dict[str, dict[str, np.ndarray]]:
    """Per-window metrics (aligned with w's windows) of the live rows under a regime."""
    t = int(models.generator.window)
    runs, streams = live_streams(models, w, regime, stride, seed, rows)
    return {row: score_live(w, runs, streams[row], stride, t, smoothing) for row in rows}
