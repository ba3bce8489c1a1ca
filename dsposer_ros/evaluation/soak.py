"""Soak of the live graph: an hour at 60 Hz with malformed input mixed in (a benchmark, not a test).

    python -m dsposer_ros.evaluation.soak [--minutes 60] [--head-hz 60] [--fault-every 60]
        [--faults burst,kill_imputation] [--out out/soak]            (also `dsposer soak`)

Starts the live graph as `dsposer up --params-file config/live.yaml` would (hand_detection in
simulated_fov mode: ground-truth hands gated by the headset's field of view; each node its own
process) in a ROS domain of its own (--domain), and is itself the headset: the bundled bag's head
poses at --head-hz and its hands at 30 Hz, the recording looped, stamps always increasing
(soak_input.py). On a schedule (soak_faults.py: every --fault-every s, closer where the run is
short, so that --minutes 5 meets every kind once) it injects: NaN poses, zero quaternions, a burst
(200 head periods held back, then sent at once), time jumps (10 s forward, 10 s back), the hands
stopping for 5 s, and a SIGKILL of each node, started again as `dsposer up` starts it (with
--standby: its standby takes over, as `dsposer up --respawn --standby`). --faults keeps to the
kinds named (a failing one, again and again).

Per fault: recovery, from the end of the fault (a kill: the restarted node's /hmd/pose
subscription discovered) until the bodies on /body/pose answer the head poses published since,
steadily (soak_faults.recovery_s), in seconds and windows (40 model frames at 30 fps); for a
kill also `outage_s`, from the kill itself (the new process's start included: reported, not
judged); and per stage of the chain, when it first answered a head pose published after the
fault's end (soak_trace.py: which node a slow recovery waited on). Per node:
PID(s), RSS (VmRSS) after the warm-up, at the end and the max, deaths nobody asked for, drops
and skips by reason from /diagnostics (those of killed processes added), internal errors. Fails
(exit 1) if a node died on its own or is not running at the end, a recovery took longer than one
window or never came, RSS grew by more than 20 % + 20 MB, or a node reported internal errors. Prints
progress, a summary and a JSON line last, and writes the JSON to --out/soak.json.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsposer_ros.evaluation import soak_faults as sf
from dsposer_ros.evaluation.bench_graph import DEFAULT_BAG, BodyWatch, cpu_seconds
from dsposer_ros.evaluation.soak_input import HEAD_TOPIC, HeadsetInput, load_frames
from dsposer_ros.evaluation.soak_trace import StageTrace, stage_summary
from dsposer_ros.resources import find_resource
from dsposer_ros.standby import NEXT_STANDBY_AFTER_S, TAKE_OVER

BAD_POSE_KINDS = ("nan_pose", "zero_quaternion")
RESTART_TIMEOUT_S = 60.0


def say(text: str) -> None:
    print(f"[soak] {text}", flush=True)


@dataclass
class GraphNode:
    planned: Any  # graph.PlannedNode
    proc: Any  # launching.NodeProcess
    pids: list[int] = field(default_factory=list)
    deaths: list[int] = field(default_factory=list)
    kills: int = 0
    rss: dict[str, float | None] = field(default_factory=lambda: {"start": None, "end": None})
    rss_max: float = 0.0
    cpu_s: float = 0.0  # of the processes gone
    old_drops: Counter[str] = field(default_factory=Counter)  # of the processes gone
    spare: Any = None  # --standby: its standby process (launching.NodeProcess), waiting
    spare_due: float | None = None  # when to start the next standby


@dataclass
class ActiveFault:
    record: dict[str, Any]
    started: float
    until: float = 0.0
    node: str = ""
    old_gids: set[bytes] = field(default_factory=set)


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.t0 = 0.0  # the first body (steady s); the schedule and --minutes count from it
        self.heads: list[tuple[int, float]] = []  # (stamp, published at) of every head pose
        self.faults: list[dict[str, Any]] = []
        self.active: ActiveFault | None = None
        self.killing: set[str] = set()
        self.wall = 0.0

    def run(self) -> dict[str, Any]:
        from dsposer_ros.graph import GraphOptions, plan
        from dsposer_ros.launching import ProcessGraph, node_command, standby_command, wait_until

        a = self.args
        frames = load_frames(a.bag, a.out, a.head_hz)
        live = find_resource("config/live.yaml")
        planned = plan(GraphOptions(mode="simulated_fov", params_file=str(live)))
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.watch = watch = BodyWatch("soak")
        # each stage's messages too: which node a slow recovery waited on (soak_trace)
        self.trace = StageTrace(watch.node, QoSProfile(depth=5000,
                                                       reliability=ReliabilityPolicy.RELIABLE))
        self.input = HeadsetInput(watch.node, frames, a.head_hz)
        self.graph = ProcessGraph(a.out / "logs")
        self.node_command, self.standby_command = node_command, standby_command
        self.nodes: dict[str, GraphNode] = {}
        try:
            for p in planned:
                proc = self.graph.start_command(p.name, node_command(p))
                self.nodes[p.name] = GraphNode(p, proc, [proc.pid])
                if a.standby:
                    self.nodes[p.name].spare_due = 0.0
            names = set(self.nodes)
            if not wait_until(lambda: names <= set(self._head_subscribers().values())
                              and watch.node.count_publishers("/body/pose") > 0, 120):  # fmt: skip
                raise SystemExit(f"soak: the graph did not come up; logs in {self.graph.log_dir}")
            self._loop()
        finally:
            for node in sorted(self.nodes.values(), key=lambda n: n.planned.stop_order):
                self.graph.stop(node.proc, timeout_s=20)
                if node.spare is not None:
                    self.graph.stop(node.spare, timeout_s=10)
            watch.close()
        return self._report()

    # -- the loop: one head period per turn -----------------------------------------------

    def _loop(self) -> None:
        a, watch = self.args, self.watch
        schedule = sf.fault_schedule(a.minutes * 60, a.fault_every, kinds=a.faults)
        plan = ", ".join(f"{f.kind}@{f.at_s:.0f}s" for f in schedule)
        say(f"{len(schedule)} faults planned: {plan}")
        period = 1.0 / a.head_hz
        self.input.base_ns = time.time_ns()
        start = time.monotonic()
        next_check = next_rss = next_progress = 0.0
        k = 0
        while True:
            delay = start + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = time.monotonic()
            if not self.t0:
                if watch.bodies:
                    self.t0 = now
                    say("first body: soak starts")
                elif now - start > 120:
                    raise SystemExit("soak: no body within 120 s of the first head pose")
            elapsed = now - self.t0 if self.t0 else -1.0
            if self.t0 and elapsed >= a.minutes * 60:
                break
            if self.t0 and self.active is None and schedule and elapsed >= schedule[0].at_s:
                self._start_fault(schedule.pop(0), now)
            self._tick(k, now)
            k += 1
            if now >= next_check:
                next_check = now + 0.5
                self._check_nodes(now)
            if self.t0 and now >= next_rss:
                next_rss = now + 5.0
                self._sample_rss(start=elapsed >= sf.WARMUP_S - 1)
            if self.t0 and now >= next_progress:
                next_progress = now + 30.0
                rss = {n: f"{g.rss_max:.0f}" for n, g in self.nodes.items()}
                say(f"{elapsed:.0f} s: {len(self.heads)} head poses, {len(watch.bodies)} "
                    f"bodies, {len(self.faults)} faults; max RSS (MB) {rss}")  # fmt: skip
        self._sample_rss(start=False)
        self.wall = time.monotonic() - self.t0
        for node in self.nodes.values():
            node.rss["end"] = sf.rss_mb(node.proc.pid)
            node.cpu_s += cpu_seconds(node.proc.pid)
        time.sleep(2.5)  # the last bodies and a /diagnostics of every node

    def _tick(self, k: int, now: float) -> None:
        f = self.active
        kind = f.record["kind"] if f else ""
        bad = kind if kind in BAD_POSE_KINDS and now < f.until else ""  # type: ignore[union-attr]
        hands = not (kind == "hands_stop" and now < f.until)  # type: ignore[union-attr]
        hold = kind == "burst"
        sent = self.input.publish(k, bad=bad, hands=hands, hold=hold)
        if hold and len(self.input.buffer) >= sf.BURST_MESSAGES:
            sent = self.input.flush()
            now = time.monotonic()
            self._end_fault(now)
        self.heads += [(s, now) for s in sent if not bad]
        if f is None or f is not self.active:
            return
        had_hands = self.input.hands_due(k)
        if (kind in BAD_POSE_KINDS and not bad) or (kind == "hands_stop" and hands and had_hands):
            self._end_fault(now)  # the first good message after the fault
        elif kind.startswith("kill_") and self._restarted(f):
            f.record["restart_s"] = round(now - f.started, 3)
            self._end_fault(now)
        elif kind.startswith("kill_") and now - f.started > RESTART_TIMEOUT_S:
            say(f"{f.node} not back {RESTART_TIMEOUT_S:g} s after the kill")
            f.record["restart_s"] = None
            self.active = None  # no end: no recovery (a problem); the next faults go on

    # -- faults ------------------------------------------------------------------------------

    def _start_fault(self, fault: sf.Fault, now: float) -> None:
        record: dict[str, Any] = {"kind": fault.kind, "at_s": round(now - self.t0, 2)}
        self.faults.append(record)
        self.active = f = ActiveFault(record, now)
        say(f"{record['at_s']:.0f} s: fault {fault.kind}")
        if fault.kind in BAD_POSE_KINDS:
            f.until = now + sf.BAD_POSE_S
        elif fault.kind == "hands_stop":
            f.until = now + sf.HANDS_STOP_S
        elif fault.kind.startswith("time_jump_"):
            sign = 1 if fault.kind.endswith("forward") else -1
            self.input.offset_ns += sign * round(sf.JUMP_S * 1e9)
            self._end_fault(now)  # the next head pose carries the new stamps
        elif fault.kind.startswith("kill_"):
            f.node = fault.kind.removeprefix("kill_")
            f.old_gids = set(self._head_subscribers())
            self._restart(f.node, kill=True)

    def _end_fault(self, now: float) -> None:
        assert self.active is not None
        self.active.record["end_s"] = round(now - self.t0, 3)
        self.active = None

    def _restart(self, name: str, kill: bool) -> None:
        """SIGKILL the node (kill) or take note of its death, and start it again."""
        node = self.nodes[name]
        status = self.watch.status.get(f"/{name}", {})
        node.old_drops.update({k: int(v) for k, v in status.items() if _is_drop(k)})
        node.cpu_s += cpu_seconds(node.proc.pid)  # before the process is reaped
        if kill:
            node.kills += 1
            self.killing.add(name)
            os.kill(node.proc.pid, signal.SIGKILL)
        node.proc.popen.wait()
        self.killing.discard(name)
        if node.spare is not None and node.spare.popen.poll() is None:
            node.spare.popen.send_signal(TAKE_OVER)  # as `dsposer up --respawn --standby`
            node.proc, node.spare = node.spare, None
            node.spare_due = time.monotonic() + NEXT_STANDBY_AFTER_S
        else:
            node.proc = self.graph.start_command(f"{name}.{len(node.pids)}",
                                                 self.node_command(node.planned))  # fmt: skip
        node.pids.append(node.proc.pid)

    def _head_subscribers(self) -> dict[bytes, str]:
        infos = self.watch.node.get_subscriptions_info_by_topic(HEAD_TOPIC)
        return {bytes(i.endpoint_gid): i.node_name for i in infos}

    def _restarted(self, f: ActiveFault) -> bool:
        """The new process subscribes to the head pose once it is ready for it (the model nodes:
        in on_configure, just before they activate)."""
        new = {g: n for g, n in self._head_subscribers().items() if g not in f.old_gids}
        return f.node in new.values()

    # -- watching the nodes ---------------------------------------------------------------

    def _check_nodes(self, now: float) -> None:
        for name, node in self.nodes.items():
            if node.spare is not None and node.spare.popen.poll() is not None:
                say(f"the standby of {name} exited while it waited (log {node.spare.log_path})")
                node.spare, node.spare_due = None, now + NEXT_STANDBY_AFTER_S
            if node.spare is None and node.spare_due is not None and now >= node.spare_due:
                node.spare = self.graph.start_command(
                    f"{name}.{len(node.pids)}.standby", self.standby_command(node.planned),
                    standby=True)  # fmt: skip
                node.spare_due = None
            code = node.proc.popen.poll()
            if code is not None and name not in self.killing:
                node.deaths.append(code)
                say(f"{name} (pid {node.proc.pid}) died on its own, exit code {code}: restarting "
                    f"(log {node.proc.log_path})")  # fmt: skip
                self._restart(name, kill=False)

    def _sample_rss(self, start: bool) -> None:
        for node in self.nodes.values():
            rss = sf.rss_mb(node.proc.pid)
            if rss is None:
                continue
            node.rss_max = max(node.rss_max, rss)
            if start and node.rss["start"] is None:
                node.rss["start"] = rss

    # -- the report -------------------------------------------------------------------------

    def _report(self) -> dict[str, Any]:
        a, watch = self.args, self.watch
        bodies = sorted(watch.bodies, key=lambda b: b[1])
        run_end = a.minutes * 60
        for i, f in enumerate(self.faults):
            if f.get("end_s") is None:
                f["recovery_s"] = None
                continue
            nxt = self.faults[i + 1]["at_s"] if i + 1 < len(self.faults) else run_end
            r = sf.recovery_s(self.t0 + f["end_s"], self.heads, bodies, a.head_hz,
                              horizon_s=nxt - f["end_s"])  # fmt: skip
            f["recovery_s"] = None if r is None else round(r, 3)
            first = sf.first_answer_s(self.t0 + f["end_s"], self.heads, bodies)
            f["first_body_s"] = None if first is None else round(first, 3)
            f["recovery_windows"] = None if r is None else round(r / sf.WINDOW_S, 2)
            f["stages"] = self.trace.by_stage(self.t0 + f["end_s"], self.heads, bodies)
            f["within_one_window"] = r is not None and r <= sf.WINDOW_S
            if f["kind"].startswith("kill_") and r is not None:
                # from the kill itself: the process's own start (Python, rclpy, the model) too
                f["outage_s"] = round(f["end_s"] - f["at_s"] + r, 3)
        nodes: dict[str, dict[str, Any]] = {}
        drops: dict[str, dict[str, int]] = {}
        for name, node in self.nodes.items():
            status = watch.status.get(f"/{name}", {})
            total = node.old_drops + Counter({k: int(v) for k, v in status.items() if _is_drop(k)})
            drops[name] = dict(sorted(total.items()))
            nodes[name] = {
                "pids": node.pids,
                "alive_at_end": node.rss["end"] is not None,
                "killed": node.kills,
                "deaths": node.deaths,
                "rss_mb": {k: None if v is None else round(v, 1) for k, v in node.rss.items()}
                | {"max": round(node.rss_max, 1)},
                "internal_errors": {
                    k: int(v) for k, v in status.items() if k.startswith("internal errors")
                },
                # every process of the node, its start included, over the soak's wall time
                "cpu_cores_mean": round(node.cpu_s / self.wall, 3),
            }
        by_kind: dict[str, dict[str, Any]] = {}
        for f in self.faults:
            k = by_kind.setdefault(f["kind"], {"n": 0, "recovery_s": [], "restart_s": []})
            k["n"] += 1
            k["recovery_s"].append(f.get("recovery_s"))
            if "restart_s" in f:
                k["restart_s"].append(f["restart_s"])
                k.setdefault("outage_s", []).append(f.get("outage_s"))
        answered = {s for s, _ in bodies}
        problems = sf.verdict(self.faults, nodes)
        missing = sorted(set(a.faults) - set(by_kind))
        if missing:
            problems.append(f"fault kinds never injected: {', '.join(missing)}")
        return {
            "benchmark": "soak", "minutes": a.minutes, "head_hz": a.head_hz,
            "restart": "standby takes over" if a.standby else "started again after the kill",
            "fault_every_s": a.fault_every, "bag": str(a.bag), "window_s": round(sf.WINDOW_S, 3),
            "thresholds": {
                "recovery": "<= one window", "steady": f">= {sf.STEADY_SHARE:.0%} of the head "
                f"poses of {sf.STEADY_S:g} s answered", "rss_growth":
                f"end <= start * {1 + sf.RSS_GROWTH_FRACTION:g} + {sf.RSS_GROWTH_MB:g} MB",
            },
            "head_poses_published": len(self.heads), "bodies_heard": len(bodies),
            "head_poses_with_a_body": len({s for s, _ in self.heads} & answered),
            "faults": self.faults, "recovery_by_kind": by_kind, "nodes": nodes, "drops": drops,
            "problems": problems, "passed": not problems, "cpu_count": os.cpu_count(),
            "load_avg_end": [round(x, 2) for x in os.getloadavg()],
        }  # fmt: skip


def _is_drop(key: str) -> bool:
    return key.startswith(("dropped: ", "skipped: "))


def summary(report: dict[str, Any]) -> list[str]:
    lines = [
        f"{report['minutes']:g} min at {report['head_hz']:g} Hz: {report['head_poses_published']} "
        f"head poses (good ones), {report['head_poses_with_a_body']} with a body, "
        f"{report['bodies_heard']} bodies"
    ]
    for kind, k in report["recovery_by_kind"].items():
        rec = ", ".join("never" if r is None else f"{r:.2f}" for r in k["recovery_s"])
        restarts = ", ".join("never" if r is None else f"{r:.1f}" for r in k["restart_s"])
        extra = f"; restart {restarts} s" if restarts else ""
        lines.append(f"  {kind:<22} x{k['n']}: recovery {rec} s{extra}")
    for f in report["faults"]:  # where the time went, for the bursts and the slow ones
        if "stages" in f and (f["kind"] == "burst" or not f.get("within_one_window")):
            lines.append(f"    {f['kind']}@{f['at_s']:.0f}s first fresh answer: "
                         f"{stage_summary(f['stages'])}")
    for name, n in report["nodes"].items():
        rss = n["rss_mb"]
        lines.append(
            f"  {name:<15} pids {n['pids']} RSS start {rss['start']} end {rss['end']} max "
            f"{rss['max']} MB; killed {n['killed']}, died {len(n['deaths'])}; drops "
            f"{report['drops'].get(name) or '-'}"
        )
    lines.append("passed" if report["passed"] else "FAILED: " + "; ".join(report["problems"]))
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="soak length after the first body")
    p.add_argument("--head-hz", type=float, default=60.0)
    p.add_argument("--fault-every", type=float, default=60.0,
                   help=f"seconds between faults (>= {sf.MIN_SPACING_S:g}; closer in a short "
                        "run, so that every kind comes once)")  # fmt: skip
    p.add_argument("--faults", type=lambda v: tuple(v.split(",")), default=sf.KINDS,
                   help="only these kinds, in turn (comma-separated; default: all: "
                        f"{','.join(sf.KINDS)})")  # fmt: skip
    p.add_argument("--bag", type=Path, default=None, help=f"default: the bundled {DEFAULT_BAG}")
    p.add_argument("--domain", type=int, default=200 + os.getpid() % 30,
                   help="ROS domain of the soak's graph (its own: faults stay out of any other "
                        "graph on this machine)")  # fmt: skip
    p.add_argument("--standby", action="store_true",
                   help="each node has a standby that takes over when it is killed, as "
                        "`dsposer up --respawn --standby` (default: started again after the kill)")
    p.add_argument("--out", type=Path, default=Path("out/soak"))
    args = p.parse_args(argv)
    try:
        sf.fault_schedule(60, 60, kinds=args.faults)
    except ValueError as err:
        p.error(str(err))
    args.bag = args.bag or find_resource(DEFAULT_BAG)
    args.out.mkdir(parents=True, exist_ok=True)
    from dsposer_ros.dds import apply_dds_environment

    apply_dds_environment()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)  # before any participant, ours or the nodes'
    report = Soak(args).run()
    for line in summary(report):
        say(line)
    path = args.out / "soak.json"
    path.write_text(json.dumps(report, indent=1) + "\n")
    say(f"wrote {path}")
    print(json.dumps(report))
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
