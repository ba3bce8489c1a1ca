"""The `dsposer` command: demo, bag tools, converters, training, evaluation and benchmarks.

Sub-commands that run ROS nodes give them the project's DDS environment (loopback unless
DSPOSER_DDS_PROFILE says otherwise). Heavy imports happen inside each sub-command.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from dsposer_ros.errors import DsposerError

# Sub-commands that are another module's own command line: name -> (module, help).
DELEGATED = {
    "train-imputer": ("dsposer_ros.training.train_imputer", "train the hand imputation ensemble"),
    "export-imputer": ("dsposer_ros.training.export_imputer", "export a checkpoint to ONNX"),
    "evaluate-imputer": ("dsposer_ros.evaluation.imputation",
                         "evaluate imputation per subset and visibility regime"),
    "imputer-by-take": ("dsposer_ros.evaluation.imputer_by_take",
                        "an imputer's invisible-frame error per take, against another"),
    "fit-imputer-blend": ("dsposer_ros.evaluation.blend_fit",
                          "fit the imputer's blend with interpolation on the validation split"),
    "fit-imputer-head-blend": ("dsposer_ros.evaluation.head_blend_fit",
                               "fit the imputer's opt-in blend with the head-only regressor"),
    "train-head-regressor": ("dsposer_ros.training.head_regressor",
                             "train the head-only hand regressor (an evaluation baseline)"),
    "bench-imputer": ("dsposer_ros.evaluation.bench_imputer", "time the imputer in onnxruntime"),
    "train-vqvae": ("dsposer_ros.training.train_vqvae", "train the body VQ-VAE (torchrun for DDP)"),
    "export-vqvae": ("dsposer_ros.training.export_vqvae", "export the body VQ-VAE to ONNX"),
    "evaluate-vqvae": ("dsposer_ros.evaluation.body_reconstruction", "VQ-VAE reconstruction"),
    "bench-vqvae": ("dsposer_ros.evaluation.bench_vqvae", "time the VQ-VAE graphs"),
    "train-regressor": ("dsposer_ros.training.train_regressor",
                        "train the deterministic body regressor"),
    "export-regressor": ("dsposer_ros.training.export_regressor",
                         "export the body regressor to ONNX + body_generator.json"),
    "evaluate-body": ("dsposer_ros.evaluation.body_generation",
                      "body generation metrics (Table 1) per regime and subset"),
    "sweep-smoothing": ("dsposer_ros.evaluation.smoothing_sweep",
                        "choose the live output smoothing on a split (validation)"),
    "plain-mlp-baseline": ("dsposer_ros.training.plain_mlp_baseline",
                           "issue 10's yardstick: a plain MLP trained for minutes, test MPJPE"),
    "train-generator": ("dsposer_ros.training.train_generator",
                        "train the body diffusion generator (torchrun for DDP)"),
    "export-generator": ("dsposer_ros.training.export_generator",
                         "export the body diffusion generator to ONNX"),
    "bench-generator": ("dsposer_ros.evaluation.bench_generator",
                        "time the body generator; steps-vs-accuracy table"),
    "bench-detection": ("dsposer_ros.detection.bench", "time hand detection per frame"),
    "bench-replay": ("dsposer_ros.evaluation.bench_replay", "time a max-rate replay (graph)"),
    "bench-graph": ("dsposer_ros.evaluation.bench_graph",
                    "head pose -> body latency of the live graph at 30 / 60 Hz, CPU per node"),
    "bench-restart": ("dsposer_ros.evaluation.bench_restart",
                      "kill a node of the live graph: back after respawn vs a standby"),
    "soak": ("dsposer_ros.evaluation.soak",
             "an hour of the live graph at 60 Hz with faults: recovery, RSS, drops per node"),
    "data-stats": ("dsposer_ros.data.stats", "visibility statistics of the motion data"),
    "dds-profile": ("dsposer_ros.dds_profiles",
                    "Fast DDS profile for a graph across hosts (peers, discovery server)"),
    "check-input": ("dsposer_ros.ros.check_input",
                    "listen to a headset stream: rates, up axis, heights, likely convention"),
    "make-bags": ("dsposer_ros.bags.converters.make_bundled", "rebuild the bundled bags"),
}


def _cmd_demo(args: argparse.Namespace) -> int:
    from dsposer_ros.demo import run_demo

    summary = run_demo(
        bag=args.bag, out_dir=args.out, rate=args.rate, mode=args.mode, model_dir=args.model,
        generator_dir=args.generator,
    )
    print(summary)
    return 0


def _cmd_up(args: argparse.Namespace) -> int:
    from dsposer_ros.graph import GraphOptions, parse_remap, plan
    from dsposer_ros.up import run

    overrides: dict[str, dict[str, object]] = {}
    if args.bag is not None and args.mode == "video":
        from dsposer_ros.demo import video_params_from_bag

        overrides["hand_detection"] = video_params_from_bag(args.bag)
    options = GraphOptions(
        bag=str(args.bag or ""), rate=args.rate, mode=args.mode or "",
        record=str(args.record or ""), params_file=str(args.params_file or ""),
        namespace=args.namespace, remaps=tuple(parse_remap(r) for r in args.remap),
        overrides=overrides, headset=args.headset or "", foxglove=args.foxglove,
        only=tuple(args.nodes), respawn=args.respawn, respawn_delay_s=args.respawn_delay,
    )  # fmt: skip
    return run(plan(options), args.log_dir, one_process=args.one_process, standby=args.standby)


def _cmd_monitor(args: argparse.Namespace) -> int:
    from dsposer_ros.ros.monitor_node import run_monitor

    return run_monitor(
        duration_s=0.0 if args.duration is None else args.duration,
        once=args.once,
        period_s=args.period,
        window_s=args.window,
    )


def _cmd_info(args: argparse.Namespace) -> int:
    from dsposer_ros.bags.io import BagReader

    with BagReader(args.bag) as bag:
        problems = bag.verify()
        duration = (bag.end_time_ns - bag.start_time_ns) / 1e9
        print(f"bag:       {args.bag}")
        print(f"duration:  {duration:.3f} s")
        print(f"messages:  {bag.message_count}")
        for info in sorted(bag.topics().values(), key=lambda i: i.topic):
            print(f"  {info.topic:<32} {info.msgtype:<40} {info.count:>7}")
    for problem in problems:
        print(f"dsposer info: error: {problem}", file=sys.stderr)
    return 1 if problems else 0


def _cmd_reindex(args: argparse.Namespace) -> int:
    from dsposer_ros.bags.reindex import reindex

    summary, problems = reindex(args.bag)
    print(summary)
    for problem in problems:
        print(f"dsposer reindex: left out: {problem}", file=sys.stderr)
    return 1 if problems else 0


def _exec_node(program: str, ros_args: list[str]) -> int:
    from dsposer_ros.dds import apply_dds_environment
    from dsposer_ros.launching import executable

    apply_dds_environment()
    path = executable(program)
    os.execv(path, [path, "--ros-args", *ros_args])
    return 0  # not reached


def _cmd_play(args: argparse.Namespace) -> int:
    from dsposer_ros.launching import ros_arg

    params = {"bag": str(args.bag), "rate": args.rate, "loop": args.loop}
    if args.topics:
        params["topics"] = args.topics
    return _exec_node(
        "bag_player", [a for k, v in params.items() for a in ("-p", f"{k}:={ros_arg(v)}")]
    )


def _cmd_record(args: argparse.Namespace) -> int:
    from dsposer_ros.launching import ros_arg

    params = {"output": str(args.output), "use_sim_time": args.use_sim_time}
    if args.topics:
        params["topics"] = args.topics
    return _exec_node(
        "bag_recorder", [a for k, v in params.items() for a in ("-p", f"{k}:={ros_arg(v)}")]
    )


def _cmd_convert(args: argparse.Namespace) -> int:
    from dsposer_ros.bags.converters.cli import run_convert

    run_convert(args.kind, args.rest)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dsposer", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="replay a bundled bag through the whole graph")
    demo.add_argument("--bag", type=Path, default=None, help="bag to replay (default: bundled)")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="result folder")
    demo.add_argument("--rate", type=float, default=1.0, help="playback speed (<= 0: max)")
    demo.add_argument("--mode", default="simulated_fov", help="hand_detection mode")
    demo.add_argument("--model", type=Path, default=None, help="imputation model folder")
    demo.add_argument("--generator", type=Path, default=None,
                      help="body generator model folder (default: its config file's)")  # fmt: skip
    demo.set_defaults(func=_cmd_demo)

    up = sub.add_parser("up", help="start the live graph (processes, or one process)")
    up.add_argument("--bag", type=Path, default=None, help="replay this bag (default: live)")
    up.add_argument("--rate", type=float, default=1.0, help="replay speed (<= 0: max)")
    up.add_argument("--mode", default=None, choices=["simulated_fov", "device", "video"],
                    help="hand_detection mode (default: its config file's)")  # fmt: skip
    up.add_argument("--params-file", type=Path, default=None,
                    help="parameter file for every node, after config/<node>.yaml")  # fmt: skip
    up.add_argument("--namespace", default="", help="namespace of the nodes")
    up.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                    help="topic remap for every node (repeatable)")  # fmt: skip
    up.add_argument("--headset", default=None,
                    choices=["rep103", "openxr", "steamvr", "unity"],
                    help="a headset driver's convention: start headset_input to convert its "
                    "poses (topics in config/headset_input.yaml); hands: device mode")  # fmt: skip
    up.add_argument("--nodes", nargs="+", default=[], metavar="NODE",
                    help="start only these nodes (the graph split across hosts: each host its "
                    "share, e.g. hand_detection imputation / body_generator)")  # fmt: skip
    up.add_argument("--one-process", action="store_true",
                    help="every node in this process (multi-threaded executor)")  # fmt: skip
    up.add_argument("--respawn", action="store_true",
                    help="start a processing node again when it dies (not the player or the "
                    "recorder); one that keeps dying right after its start stops the graph")
    up.add_argument("--respawn-delay", type=float, default=0.5, metavar="S",
                    help="seconds before a dead node is started again (default 0.5)")
    up.add_argument("--standby", action="store_true",
                    help="with --respawn: keep a spare process per processing node, imported "
                    "and waiting, that takes over at once when the node dies")  # fmt: skip
    up.add_argument("--record", type=Path, default=None, help="record the chain into this bag")
    up.add_argument("--log-dir", type=Path, default=Path("out/up/logs"), help="node logs")
    up.add_argument("--foxglove", action="store_true",
                    help="serve the topics to Foxglove (ws://127.0.0.1:8765, "
                         "config/foxglove_bridge.yaml)")  # fmt: skip
    up.set_defaults(func=_cmd_up)

    monitor = sub.add_parser("monitor", help="topic rates, latency, drops, node states (live)")
    monitor.add_argument("--once", action="store_true", help="print one report and exit")
    monitor.add_argument("--duration", type=float, default=None, help="run this long (s), exit")
    monitor.add_argument("--period", type=float, default=1.0, help="refresh every (s)")
    monitor.add_argument("--window", type=float, default=5.0, help="rates/latency over (s)")
    monitor.set_defaults(func=_cmd_monitor)

    info = sub.add_parser("info", help="topics, types and counts of a bag")
    info.add_argument("bag", type=Path)
    info.set_defaults(func=_cmd_info)

    reindex = sub.add_parser(
        "reindex", help="rewrite a bag whose recorder was killed as a finished one"
    )
    reindex.add_argument("bag", type=Path)
    reindex.set_defaults(func=_cmd_reindex)

    play = sub.add_parser("play", help="play a bag (like ros2 bag play)")
    play.add_argument("bag", type=Path)
    play.add_argument("--rate", type=float, default=1.0)
    play.add_argument("--loop", action="store_true")
    play.add_argument("--topics", nargs="*", default=[])
    play.set_defaults(func=_cmd_play)

    record = sub.add_parser("record", help="record topics to a new bag (like ros2 bag record)")
    record.add_argument("output", type=Path)
    record.add_argument("--topics", nargs="*", default=[])
    record.add_argument("--use-sim-time", action="store_true")
    record.set_defaults(func=_cmd_record)

    convert = sub.add_parser("convert", help="recording -> bag: bvh, bandai, amass, egoexo")
    convert.add_argument("kind", choices=["bvh", "bandai", "amass", "egoexo"])
    convert.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of the converter")
    convert.set_defaults(func=_cmd_convert)

    for name, (_, help_text) in DELEGATED.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        module = importlib.import_module(DELEGATED[argv[0]][0])
        sys.argv = [f"dsposer {argv[0]}", *argv[1:]]
        sys.exit(module.main(argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        sys.exit(args.func(args))
    except DsposerError as err:
        # One line, whatever the library put in the message.
        print(f"dsposer {args.command}: error: {' '.join(str(err).split())}", file=sys.stderr)
        sys.exit(1)
    except BrokenPipeError:
        # `dsposer info BAG | head`: the reader left; that is not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)


if __name__ == "__main__":
    main()
