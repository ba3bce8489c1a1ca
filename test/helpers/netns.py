"""Two network namespaces joined by a veth pair, made and removed by the test itself.

Each namespace has only its end of the pair (10.231.0.1 and 10.231.0.2, /30) and its own lo:
nothing outside is reachable, so a "multi-host" graph in them sends no traffic elsewhere.
Needs root (CAP_NET_ADMIN); callers skip where `ip netns add` is refused.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

ADDRESSES = ("10.231.0.1", "10.231.0.2")


@dataclass(frozen=True)
class Hosts:
    names: tuple[str, str]
    addresses: tuple[str, str] = ADDRESSES

    def command(self, host: int, argv: list[str]) -> list[str]:
        """argv run inside namespace `host` (0 or 1), environment inherited."""
        return ["ip", "netns", "exec", self.names[host], *argv]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


def netns_refusal() -> str | None:
    """Why namespaces cannot be made here (None: they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"dspprobe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except (subprocess.CalledProcessError, FileNotFoundError, subprocess.TimeoutExpired) as err:
        return f"ip netns add refused: {getattr(err, 'stderr', err)}"
    _ip("netns", "del", probe)
    return None


def _wait_for_carrier(names: tuple[str, str], veth: tuple[str, str], timeout_s: float = 10) -> None:
    """A veth end has no carrier for a moment after both are up; Fast DDS skips such links."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        states = [
            subprocess.run(["ip", "-n", n, "-br", "link", "show", "dev", v],
                           capture_output=True, text=True, timeout=10).stdout.split()
            for n, v in zip(names, veth, strict=True)
        ]  # fmt: skip
        if all(len(s) > 1 and s[1] == "UP" for s in states):
            return
        time.sleep(0.1)
    raise RuntimeError(f"veth pair {veth} did not come up")


@contextmanager
def two_hosts() -> Iterator[Hosts]:
    tag = f"{os.getpid() % 100000}"
    names = (f"dspa{tag}", f"dspb{tag}")
    veth = (f"dspva{tag}", f"dspvb{tag}")
    made: list[str] = []
    try:
        for n in names:
            _ip("netns", "add", n)
            made.append(n)
        _ip("link", "add", veth[0], "netns", names[0], "type", "veth",
            "peer", "name", veth[1], "netns", names[1])  # fmt: skip
        for n, v, a in zip(names, veth, ADDRESSES, strict=True):
            _ip("-n", n, "addr", "add", f"{a}/30", "dev", v)
            _ip("-n", n, "link", "set", v, "up")
            _ip("-n", n, "link", "set", "lo", "up")
        _wait_for_carrier(names, veth)
        yield Hosts(names)
    finally:
        for n in made:  # deleting a namespace deletes its end of the pair, and so the pair
            subprocess.run(["ip", "netns", "del", n], capture_output=True, timeout=10)
