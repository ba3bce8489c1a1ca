"""`dsposer convert bvh|bandai|amass|egoexo ...`: recordings -> rosbag2 MCAP bags."""

from __future__ import annotations

import argparse
from pathlib import Path

from dsposer_ros.signals.visibility import FovConfig


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="new bag folder")
    p.add_argument("--fov-deg", type=float, default=90.0, help="visibility cone, full angle")
    p.add_argument("--overwrite", action="store_true")


def _rate(p: argparse.ArgumentParser, source: str) -> None:
    p.add_argument("--fps", type=float, default=30.0, help="the bag's frame rate (default 30)")
    p.add_argument("--keep-rate", action="store_true", help=f"keep the {source}'s own frame rate")


def _parser(kind: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"dsposer convert {kind}")
    if kind == "bvh":
        p.add_argument("bvh", type=Path)
        p.add_argument("--mapping", default="bandai", help="config/skeletons/<name>.yaml or a path")
        p.add_argument("--start-s", type=float, default=0.0)
        p.add_argument("--duration-s", type=float, default=None)
        p.add_argument(
            "--no-unit-check",
            action="store_true",
            help="convert even if the standing head is not 1.0-2.2 m above the feet",
        )
        _rate(p, "file")
    elif kind == "bandai":
        p.add_argument("take", help="take name, e.g. dataset-2_wave-left-hand_exhausted_027")
        p.add_argument("--start-s", type=float, default=0.0)
        p.add_argument("--duration-s", type=float, default=None)
    elif kind == "amass":
        p.add_argument("npz", type=Path, help="AMASS take (.npz)")
        p.add_argument("--model", type=Path, required=True, help="SMPL / SMPL+H model (.npz)")
        _rate(p, "take")
    elif kind == "egoexo":
        p.add_argument("--camera-pose", type=Path)
        p.add_argument("--body", type=Path)
        p.add_argument("--hands", type=Path)
        p.add_argument("--trajectory", type=Path, help="Aria closed_loop_trajectory.csv")
        p.add_argument("--camera", default=None, help="camera name, e.g. aria01")
        p.add_argument(
            "--video-fps",
            type=float,
            default=30.0,
            help="frame rate of the annotations and camera poses (default 30)",
        )
        _rate(p, "video")
    _common(p)
    return p


def run_convert(kind: str, argv: list[str]) -> Path:
    args = _parser(kind).parse_args(argv)
    fov = FovConfig(cone_deg=args.fov_deg)
    common = {"fov": fov, "overwrite": args.overwrite}
    if kind == "bvh":
        from dsposer_ros.bags.converters.bvh import convert_bvh

        out = convert_bvh(args.bvh, args.out, mapping=args.mapping, start_s=args.start_s,
                          duration_s=args.duration_s, fps=args.fps, keep_rate=args.keep_rate,
                          check_units=not args.no_unit_check, **common)  # fmt: skip
    elif kind == "bandai":
        from dsposer_ros.bags.converters.bvh import convert_bandai_take

        out = convert_bandai_take(args.take, args.out, start_s=args.start_s,
                                  duration_s=args.duration_s, **common)  # fmt: skip
    elif kind == "amass":
        from dsposer_ros.bags.converters.amass import convert_amass

        out = convert_amass(args.npz, args.model, args.out, fps=args.fps,
                            keep_rate=args.keep_rate, **common)  # fmt: skip
    else:
        from dsposer_ros.bags.converters.egoexo import convert_egoexo

        out = convert_egoexo(args.out, camera_pose_json=args.camera_pose, body_json=args.body,
                             hand_json=args.hands, trajectory_csv=args.trajectory,
                             camera=args.camera, video_fps=args.video_fps, fps=args.fps,
                             keep_rate=args.keep_rate, **common)  # fmt: skip
    print(f"wrote {out}")
    return out
