"""Which UDP sockets a process holds, and on which address (from /proc, Linux only).

The loopback test and `dsposer check-network` use it to prove that DDS stays on 127.0.0.1.
"""

from __future__ import annotations

import os
import socket
import struct
from pathlib import Path
from typing import NamedTuple


class UdpSocket(NamedTuple):
    pid: int
    family: str  # "udp" or "udp6"
    address: str
    port: int


def _fd_targets(pid: int) -> list[str]:
    """What each open file descriptor of the process points at (fds closed meanwhile skipped)."""
    targets = []
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            targets.append(os.readlink(fd))
        except OSError:
            continue
    return targets


def _socket_inodes(pid: int) -> set[int]:
    return {int(t[8:-1]) for t in _fd_targets(pid) if t.startswith("socket:[")}


def _decode(hex_address: str, family: str) -> tuple[str, int]:
    addr, port = hex_address.split(":")
    raw = bytes.fromhex(addr)
    if family == "udp":
        return socket.inet_ntop(
            socket.AF_INET, struct.pack("<I", struct.unpack(">I", raw)[0])
        ), int(port, 16)
    words = struct.unpack("<4I", raw)
    return socket.inet_ntop(socket.AF_INET6, struct.pack(">4I", *words)), int(port, 16)


def udp_sockets(pid: int) -> list[UdpSocket]:
    inodes = _socket_inodes(pid)
    found: list[UdpSocket] = []
    for family in ("udp", "udp6"):
        table = Path(f"/proc/{pid}/net/{family}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if int(fields[9]) in inodes:
                address, port = _decode(fields[1], family)
                found.append(UdpSocket(pid, family, address, port))
    return found


def shared_memory_files(pid: int) -> list[str]:
    """Fast DDS shared-memory segments and port files the process has mapped or open."""
    names: set[str] = set()
    maps = Path(f"/proc/{pid}/maps")
    if maps.exists():
        names.update(
            line.split()[-1] for line in maps.read_text().splitlines() if "/dev/shm/" in line
        )
    names.update(t for t in _fd_targets(pid) if t.startswith("/dev/shm/"))
    return sorted(names)
