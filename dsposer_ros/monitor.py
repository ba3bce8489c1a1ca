"""What `dsposer monitor` shows: topic rates, end-to-end latency, node states and drops. No rclpy
(the subscriptions are in dsposer_ros/ros/monitor_node.py).

Latency travels with the data: every message of the chain carries in its header the stamp of the
head pose it answers (an imputed window: its newest frame's), so latency = when it arrived here
minus when that head pose was current:
- live (no /clock): arrival time on the system clock minus the stamp (the headset driver stamps
  in system time; a driver on another machine needs synchronised clocks);
- replay (a /clock is heard, use_sim_time, and the stamp is nearer its time than the system
  clock's): arrival minus the moment the /clock reached the stamp, both on this machine's
  steady clock. The bag's stamps are years old, and reading the
  /clock at arrival would round to its steps (a frame): this gives wall seconds at any rate.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field

from dsposer_ros.metering import LatencyWindow, RateMeter, format_percentiles

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
# A node that has sent no status for this long is shown as gone.
NODE_STALE_S = 3.0
# /clock heard within this long: the graph runs on bag time.
CLOCK_FRESH_S = 2.0


@dataclass
class NodeStatus:
    level: int
    message: str
    values: dict[str, str]
    received: float  # steady s


class ClockTrack:
    """When (steady s) the /clock reached each bag time (ns)."""

    def __init__(self, keep: int = 8192) -> None:
        self._sim: deque[int] = deque(maxlen=keep)
        self._steady: deque[float] = deque(maxlen=keep)

    def tick(self, sim_ns: int, now: float) -> None:
        if self._sim and sim_ns < self._sim[-1]:
            self._sim.clear()  # the bag looped
            self._steady.clear()
        self._sim.append(sim_ns)
        self._steady.append(now)

    @property
    def last_heard(self) -> float | None:
        return self._steady[-1] if self._steady else None

    @property
    def last_sim_ns(self) -> int | None:
        return self._sim[-1] if self._sim else None

    def reached(self, stamp_ns: int, now: float) -> float | None:
        """Steady time the clock first reached `stamp_ns`; `now` if it has not yet (a message
        can arrive before the /clock tick of its own time); None before any tick."""
        if not self._sim:
            return None
        i = bisect.bisect_left(self._sim, stamp_ns)
        return self._steady[i] if i < len(self._sim) else now


@dataclass
class TopicStats:
    rate: RateMeter
    latency: LatencyWindow


@dataclass
class MonitorState:
    topics: list[str]
    window_s: float = 5.0
    stats: dict[str, TopicStats] = field(default_factory=dict)
    nodes: dict[str, NodeStatus] = field(default_factory=dict)
    clock: ClockTrack = field(default_factory=ClockTrack)

    def __post_init__(self) -> None:
        for topic in self.topics:
            self.stats[topic] = TopicStats(RateMeter(self.window_s), LatencyWindow(self.window_s))

    def on_clock(self, sim_ns: int, now: float) -> None:
        self.clock.tick(sim_ns, now)

    def sim_time(self, now: float) -> bool:
        heard = self.clock.last_heard
        return heard is not None and now - heard < CLOCK_FRESH_S

    def on_message(self, topic: str, stamp_ns: int | None, now: float, system_ns: int) -> None:
        """A message of the chain arrived: `now` steady s, `system_ns` the system clock."""
        stats = self.stats[topic]
        stats.rate.tick(now)
        if not stamp_ns:
            return
        last_sim = self.clock.last_sim_ns
        # A stamp is on whichever time base it is nearer: a bag's /clock or the system clock
        # (a window that comes after the bag stopped is still on bag time).
        if last_sim is not None and abs(stamp_ns - last_sim) < abs(stamp_ns - system_ns):
            reached = self.clock.reached(stamp_ns, now)
            latency = None if reached is None else max(now - reached, 0.0)
        else:
            latency = (system_ns - stamp_ns) * 1e-9
        if latency is not None:
            stats.latency.add(now, latency)

    def on_status(self, name: str, level: int, message: str, values: dict[str, str], now: float):
        self.nodes[name] = NodeStatus(level, message, values, now)

    def render(self, now: float) -> str:
        basis = "bag time (/clock)" if self.sim_time(now) else "system clock"
        lines = [
            f"dsposer monitor: rates and latency over the last {self.window_s:g} s; "
            f"latency from the head pose stamp ({basis})",
            "",
            f"{'topic':<24}{'rate Hz':>9}{'msgs':>8}   latency ms (end to end)",
        ]
        for topic in self.topics:
            s = self.stats[topic]
            latency = format_percentiles(s.latency.percentiles(now))
            lines.append(f"{topic:<24}{s.rate.rate(now):>9.1f}{s.rate.total:>8}   {latency}")
        lines += ["", f"{'node':<24}{'level':<7}{'state':<28}message"]
        if not self.nodes:
            lines.append("(no /diagnostics yet)")
        for name, status in sorted(self.nodes.items()):
            level = 3 if now - status.received > NODE_STALE_S else status.level
            state = status.values.get("state", "-")
            lines.append(f"{name:<24}{LEVELS.get(level, '?'):<7}{state:<28}{status.message}")
        lines += ["", "node rates and latency (from /diagnostics)"]
        for name, status in sorted(self.nodes.items()):
            for key, value in status.values.items():
                if key.startswith(
                    ("input rate", "output rate", "latency", "reader delay", "window fill")
                ):
                    lines.append(f"  {name:<22}{key:<48}{value}")
        drops = [
            (name, key, value)
            for name, status in sorted(self.nodes.items())
            for key, value in status.values.items()
            if key.startswith(("dropped: ", "skipped: ")) and value not in ("0", "")
        ]
        lines += ["", "drops by reason" if drops else "drops by reason: none"]
        lines += [f"  {name:<22}{key:<64}{value:>8}" for name, key, value in drops]
        return "\n".join(lines)
