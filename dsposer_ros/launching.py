"""Start and stop the project's nodes as separate processes (launch is not on PyPI).

Used by `dsposer demo`, the tests and the benchmarks. Every process gets the project's DDS
environment (loopback by default, see dsposer_ros/dds.py) and one ROS_DOMAIN_ID, writes its output
to a log file, and is stopped with SIGINT (then SIGTERM, then SIGKILL) so bags are closed properly.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsposer_ros.dds import apply_dds_environment
from dsposer_ros.errors import DsposerError
from dsposer_ros.resources import find_resource


def ros_arg(value: Any) -> str:
    """A parameter value as `--ros-args -p name:=value` wants it (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(f"'{v}'" if isinstance(v, str) else ros_arg(v) for v in value) + "]"
    return str(value)


def executable(name: str) -> str:
    """A console script of this package: next to the interpreter first, then on PATH."""
    beside = Path(sys.executable).parent / name
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        raise DsposerError(f"executable {name} not found (is dsposer_ros installed?)")
    return found


def default_params_file(program: str) -> Path | None:
    """config/<program>.yaml of this package, if there is one."""
    try:
        return find_resource(f"config/{program}.yaml")
    except DsposerError:
        return None


@dataclass
class NodeProcess:
    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    @property
    def pid(self) -> int:
        return self.popen.pid


@dataclass
class ProcessGraph:
    """A set of node processes sharing one DDS environment and one log folder."""

    log_dir: Path
    domain_id: int | None = None
    processes: list[NodeProcess] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ)
        apply_dds_environment(self.env)
        if self.domain_id is not None:
            self.env["ROS_DOMAIN_ID"] = str(self.domain_id)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")

    def start(
        self,
        program: str,
        params: dict[str, Any] | None = None,
        *,
        name: str | None = None,
        params_file: Path | None = None,
        remap: dict[str, str] | None = None,
    ) -> NodeProcess:
        name = name or program
        cmd = [executable(program), "--ros-args"]
        if params_file is None:
            params_file = default_params_file(program)
        if params_file is not None:
            cmd += ["--params-file", str(params_file)]
        for key, value in (params or {}).items():
            cmd += ["-p", f"{key}:={ros_arg(value)}"]
        for src, dst in (remap or {}).items():
            cmd += ["-r", f"{src}:={dst}"]
        log_path = self.log_dir / f"{name}.log"
        with log_path.open("wb") as log:
            popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env)
        proc = NodeProcess(name, popen, log_path)
        self.processes.append(proc)
        return proc

    def wait(self, proc: NodeProcess, timeout_s: float) -> int:
        try:
            return proc.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired as err:
            raise DsposerError(
                f"{proc.name} did not finish within {timeout_s} s; log:\n{proc.log()[-2000:]}"
            ) from err

    def stop(self, proc: NodeProcess, timeout_s: float = 10.0) -> int:
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGINT)
            try:
                return proc.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.popen.terminate()
                try:
                    return proc.popen.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    proc.popen.kill()
                    return proc.popen.wait()
        return int(proc.popen.returncode)

    def stop_all(self) -> None:
        for proc in reversed(self.processes):
            self.stop(proc)

    def __enter__(self) -> ProcessGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def wait_until(predicate: Any, timeout_s: float, period_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())
