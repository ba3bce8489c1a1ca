"""Make the small bags shipped in bags/ from held-out *test*-split Bandai takes.

    python -m dsposer_ros.bags.converters.make_bundled [--out bags] [--cache-dir DIR]
    python -m dsposer_ros.bags.converters.make_bundled --benchmark 40   # conversion speed

No Bandai take is longer than ~13 s in the test split (dataset 2 takes are 4-9 s), so the demo
bag chains several test takes: each is moved so that its first pelvis position is at the world
origin (horizontally), and the next starts GAP_S after the previous one's last frame (a gap in the
stamps, where a consumer should reset its history). The takes and their start times are printed
and listed in bags/README.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dsposer_ros import skeleton as sk
from dsposer_ros.bags.converters.bvh import convert_bandai_take, track_from_canonical
from dsposer_ros.bags.converters.common import (
    ImuTrack,
    MotionTrack,
    synthesise_imu,
    write_motion_bag,
)
from dsposer_ros.bags.messages import BASE_STAMP_NS
from dsposer_ros.data import windows
from dsposer_ros.errors import DataError
from dsposer_ros.geometry import quat_to_matrix

GAP_S = 1.0
# name -> takes (all from the test split; checked when made)
BUNDLES: dict[str, tuple[str, ...]] = {
    # hand-action takes where the simulated 90 deg FoV sees the hands part of the time
    "bandai_demo_hands": (
        "dataset-2_wave-left-hand_exhausted_027",
        "dataset-2_wave-both-hands_masculine_012",
        "dataset-2_raise-up-left-hand_exhausted_038",
        "dataset-2_wave-right-hand_normal_029",
        "dataset-1_guide_happy_001",
        "dataset-2_wave-left-hand_exhausted_028",
    ),
    "bandai_test_walk": ("dataset-2_walk_active_017",),
    "bandai_test_wave": ("dataset-2_wave-both-hands_normal_030",),
}


def _take_tracks(take: str, cache_dir: str | Path | None) -> tuple[MotionTrack, ImuTrack]:
    c = windows.get_corpus(cache_dir)
    sl = c.take_slice(c.take_index(take))
    joints = c.joints[sl].astype(np.float64)
    joints[..., :2] -= joints[0, sk.PELVIS, :2]  # start at the origin
    track = track_from_canonical(
        joints,
        quat_to_matrix(c.quats[sl]),
        float(c.fps[c.take_index(take)]),
        windows.hmd_alignment(cache_dir),
    )
    return track, synthesise_imu(track)


def chain_takes(
    takes: tuple[str, ...], cache_dir: str | Path | None = None
) -> tuple[MotionTrack, ImuTrack, list[tuple[str, float, int]]]:
    """One MotionTrack of several takes with GAP_S gaps; returns (track, imu, [(take, t0 s, n)])."""
    parts, imus, listing = [], [], []
    t0_ns = BASE_STAMP_NS
    for take in takes:
        if windows.split_of(take) != "test":
            raise DataError(f"{take} is in the {windows.split_of(take)} split, not test")
        tr, imu = _take_tracks(take, cache_dir)
        stamps = t0_ns + np.round(np.arange(tr.num_frames) * 1e9 / tr.fps).astype(np.int64)
        tr.stamps_ns = stamps
        imu.stamps_ns = stamps
        parts.append(tr)
        imus.append(imu)
        listing.append((take, (t0_ns - BASE_STAMP_NS) / 1e9, tr.num_frames))
        t0_ns = int(stamps[-1]) + round(GAP_S * 1e9)

    def cat(name: str, objs: list) -> np.ndarray:
        return np.concatenate([getattr(o, name) for o in objs])

    track = MotionTrack(
        fps=parts[0].fps,
        head_position=cat("head_position", parts),
        head_quat=cat("head_quat", parts),
        wrist_position=cat("wrist_position", parts),
        wrist_quat=cat("wrist_quat", parts),
        body_position=cat("body_position", parts),
        body_quat=cat("body_quat", parts),
        stamps_ns=cat("stamps_ns", parts),
    )
    imu = ImuTrack(
        cat("stamps_ns", imus),
        cat("angular_velocity", imus),
        cat("linear_acceleration", imus),
        cat("quat", imus),
    )
    return track, imu, listing


def make_bundled(
    out_dir: Path = Path("bags"), cache_dir: str | Path | None = None, overwrite: bool = True
) -> dict[str, list[tuple[str, float, int]]]:
    """Write every bundle in BUNDLES under ``out_dir``; returns the takes of each."""
    made = {}
    for name, takes in BUNDLES.items():
        track, imu, listing = chain_takes(takes, cache_dir)
        write_motion_bag(out_dir / name, track, imu, overwrite=overwrite, progress=False)
        made[name] = listing
        for take, t0, n in listing:
            print(f"{name}: {take} at {t0:.3f} s, {n} frames")
    return made


def benchmark(n_takes: int, cache_dir: str | Path | None = None, out: Path | None = None) -> float:
    """Convert the first n test takes (one bag each); print seconds per frame and the estimate
    for all Bandai frames. Returns seconds per frame."""
    import tempfile

    c = windows.get_corpus(cache_dir)
    names = [str(t) for t in c.take if windows.split_of(str(t)) == "test"][:n_takes]
    frames = 0
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        start = time.perf_counter()
        for i, take in enumerate(names):
            convert_bandai_take(take, Path(tmp) / f"b{i}", cache_dir=cache_dir, progress=False)
            frames += int(c.take_len[c.take_index(take)])
        elapsed = time.perf_counter() - start
        size = sum(f.stat().st_size for f in Path(tmp).rglob("*") if f.is_file())
    per_frame = elapsed / frames
    total = c.num_frames
    print(
        f"converted {len(names)} takes, {frames} frames in {elapsed:.1f} s "
        f"({1e3 * per_frame:.2f} ms/frame, {size / frames / 1e3:.2f} kB/frame); all "
        f"{total} frames: ~{per_frame * total / 60:.1f} min, ~{size / frames * total / 1e9:.2f} GB"
    )
    return per_frame


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("bags"))
    p.add_argument("--cache-dir", type=Path, default=None)
    p.add_argument(
        "--benchmark",
        type=int,
        default=0,
        metavar="N",
        help="time converting N test takes instead of making the bundle",
    )
    args = p.parse_args(argv)
    if args.benchmark:
        benchmark(args.benchmark, args.cache_dir)
        return 0
    make_bundled(args.out, args.cache_dir)
    from dsposer_ros.bags.converters.egocentric import DEFAULT_TAKE, convert_egocentric

    convert_egocentric(DEFAULT_TAKE, args.out / "bandai_test_egocentric",
                       cache_dir=args.cache_dir, overwrite=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
