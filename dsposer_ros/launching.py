"""Start and stop the project's nodes as separate processes (launch is not on PyPI).

Used by `dsposer demo`, the tests and the benchmarks. Every process gets the project's DDS
environment (loopback by default, see dsposer_ros/dds.py) and one ROS_DOMAIN_ID, writes its output
to a log file, and is stopped with SIGINT (then SIGTERM, then SIGKILL) so bags are closed properly.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from dsposer_ros.dds import apply_dds_environment
from dsposer_ros.errors import DsposerError
from dsposer_ros.resources import find_resource


def ros_arg(value: Any) -> str:
    """A parameter value as `--ros-args -p name:=value` wants it (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(f"'{v}'" if isinstance(v, str) else ros_arg(v) for v in value) + "]"
    if isinstance(value, str) and _not_a_yaml_string(value):
        # "" would reach rcl as no value at all, "true" or "1.0" as a bool or a double
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def _not_a_yaml_string(text: str) -> bool:
    import yaml

    try:
        return not isinstance(yaml.safe_load(text), str)
    except yaml.YAMLError:
        return True


def executable(name: str) -> str:
    """A console script of this package: next to the interpreter first, then on PATH."""
    beside = Path(sys.executable).parent / name
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        raise DsposerError(f"executable {name} not found (is dsposer_ros installed?)")
    return found


def node_program(name: str) -> list[str]:
    """The command that runs node `name`: its console script, or, where an install predates the
    node (an editable install made before its console script existed), its module run by this
    interpreter."""
    try:
        return [executable(name)]
    except DsposerError:
        from dsposer_ros.graph import NODES

        for entry in NODES:
            if entry.executable == name:
                return [sys.executable, "-m", entry.node_class.partition(":")[0]]
        raise


def default_params_file(program: str) -> Path | None:
    """config/<program>.yaml of this package, if there is one."""
    try:
        return find_resource(f"config/{program}.yaml")
    except DsposerError:
        return None


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux), so a killed `dsposer up`
    leaves no node behind although its nodes run in their own session."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _standby_child() -> None:
    """_die_with_parent, and the standby's signals blocked from before exec (the mask is
    inherited), so a takeover or a stop sent while Python starts waits for it."""
    _die_with_parent()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1, signal.SIGINT, signal.SIGTERM})


def _echo_lines(stream: IO[bytes], log_path: Path, prefix: str, lock: threading.Lock,
                append: bool = False) -> None:
    """Copy a child's output to its log file and, each line prefixed, to our stdout."""
    with log_path.open("ab" if append else "wb") as log:
        for line in iter(stream.readline, b""):
            log.write(line)
            log.flush()
            with lock:
                sys.stdout.write(f"{prefix}{line.decode(errors='replace')}")
                sys.stdout.flush()


@dataclass
class NodeProcess:
    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    echo_thread: threading.Thread | None = None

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
        self._echo_lock = threading.Lock()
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
        cmd = [*node_program(program), "--ros-args"]
        if params_file is None:
            params_file = default_params_file(program)
        if params_file is not None:
            cmd += ["--params-file", str(params_file)]
        for key, value in (params or {}).items():
            cmd += ["-p", f"{key}:={ros_arg(value)}"]
        for src, dst in (remap or {}).items():
            cmd += ["-r", f"{src}:={dst}"]
        return self._launch(name, cmd)

    def start_planned(self, node: Any) -> NodeProcess:
        """A graph.PlannedNode (graph.plan), its output to <log_dir>/<name>.log only."""
        return self._launch(node.name, node_command(node))

    def _launch(self, name: str, cmd: list[str]) -> NodeProcess:
        log_path = self.log_dir / f"{name}.log"
        with log_path.open("wb") as log:
            popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env)
        proc = NodeProcess(name, popen, log_path)
        self.processes.append(proc)
        return proc

    def start_command(self, name: str, cmd: list[str], standby: bool = False) -> NodeProcess:
        """Start `cmd` in a session of its own (a Ctrl-C in the terminal reaches only us, and we
        stop the nodes in order), its output to <log_dir>/<name>.log and to stdout as
        `[name] line`. standby: cmd is a dsposer_ros.standby process."""
        popen = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=self.env,
            start_new_session=True, preexec_fn=_standby_child if standby else _die_with_parent,
        )  # fmt: skip
        log_path = self.log_dir / f"{name}.log"
        # a node started again (respawn, a standby) adds to its log: the last words of the one
        # that died stay there
        again = any(p.name == name for p in self.processes)
        assert popen.stdout is not None
        thread = threading.Thread(
            target=_echo_lines,
            args=(popen.stdout, log_path, f"[{name}] ", self._echo_lock, again), daemon=True,
        )  # fmt: skip
        thread.start()
        proc = NodeProcess(name, popen, log_path, thread)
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
        """SIGINT (the node drains and exits), then SIGTERM, then SIGKILL; -> its exit code."""
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGINT)
            try:
                proc.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.popen.terminate()
                try:
                    proc.popen.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    proc.popen.kill()
                    proc.popen.wait()
        if proc.echo_thread is not None:
            proc.echo_thread.join(timeout=2.0)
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


def standby_command(node: Any) -> list[str]:
    """node_command's node as a standby (dsposer_ros.standby): imported, waiting to take over."""
    from dsposer_ros.graph import NODES

    entry = next(e for e in NODES if e.executable == node.executable)
    preload = ["--preload", "onnxruntime"] if entry.loads_model(node.params) else []
    module = entry.node_class.partition(":")[0]
    return [sys.executable, "-m", "dsposer_ros.standby", *preload, module,
            *node_command(node)[1:]]  # fmt: skip


def node_command(node: Any) -> list[str]:
    """A graph.PlannedNode as a command line: its config file, then the run's parameter file,
    then the run's parameters (later ones win), remaps and namespace."""
    cmd = [*node_program(node.executable), "--ros-args"]
    for path in node.params_files:
        cmd += ["--params-file", str(path)]
    for key, value in node.params.items():
        cmd += ["-p", f"{key}:={ros_arg(value)}"]
    for source, target in node.remaps:
        cmd += ["-r", f"{source}:={target}"]
    if node.namespace.strip("/"):
        cmd += ["-r", f"__ns:=/{node.namespace.strip('/')}"]
    return cmd
