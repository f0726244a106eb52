"""Start GlassLoc nodes as separate OS processes (no launch_ros wheel exists for this setup).

Used by the graph test harness and by the demo launcher: finds an executable the way ``ros2 run`` does
(``<prefix>/lib/<package>/<executable>`` on AMENT_PREFIX_PATH), passes parameters as a ROS params file, keeps
DDS on loopback, logs to a file, and stops the process with SIGINT first so the node shuts down cleanly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml


class ExecutableNotFoundError(FileNotFoundError):
    """No ``lib/<package>/<executable>`` on any prefix of AMENT_PREFIX_PATH (is the workspace built/sourced?)."""


def find_executable(package: str, executable: str, prefixes: Sequence[str | Path] | None = None) -> Path:
    """Locate ``<prefix>/lib/<package>/<executable>`` like ``ros2 run``."""
    if prefixes is None:
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        candidate = Path(prefix) / "lib" / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise ExecutableNotFoundError(
        f"executable '{executable}' of package '{package}' not found under lib/{package}/ of {list(prefixes)}"
    )


def write_params_file(path: Path, params: Mapping[str, Any], node_name: str = "/**") -> Path:
    """Write a ROS 2 parameter YAML ({node: {ros__parameters: params}})."""
    path.write_text(yaml.safe_dump({node_name: {"ros__parameters": dict(params)}}, sort_keys=True))
    return path


def loopback_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a DDS process that never leaves this machine, on ``domain_id``."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


class NodeProcess:
    """One node running as a child process, with its output in a log file."""

    def __init__(
        self,
        package: str,
        executable: str,
        *,
        log_dir: Path,
        domain_id: int,
        name: str | None = None,
        params: Mapping[str, Any] | None = None,
        params_files: Sequence[str | Path] = (),
        remappings: Mapping[str, str] | None = None,
        extra_args: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.package = package
        self.executable = executable
        self.name = name or executable
        self.oneshot = False  # a process expected to finish on its own (exit 0 is not a failure)
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f"{self.name}.log"
        cmd: list[str] = [str(find_executable(package, executable)), *extra_args, "--ros-args"]
        if name:
            cmd += ["-r", f"__node:={name}"]
        for src, dst in (remappings or {}).items():
            cmd += ["-r", f"{src}:={dst}"]
        for f in params_files:
            cmd += ["--params-file", str(f)]
        if params:
            cmd += ["--params-file", str(write_params_file(log_dir / f"{self.name}.params.yaml", params))]
        self.cmd = cmd
        self._log = self.log_path.open("wb")
        self.process = subprocess.Popen(
            cmd, stdout=self._log, stderr=subprocess.STDOUT, env=loopback_env(domain_id, env), start_new_session=True
        )

    def alive(self) -> bool:
        return self.process.poll() is None

    def log_text(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (clean rclpy shutdown), then SIGTERM, then SIGKILL. Returns the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.process.poll() is not None:
                break
            try:
                os.killpg(self.process.pid, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + wait
            while self.process.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
        code = self.process.wait(timeout=5.0)
        self._log.close()
        return code


def load_launch_file(path: Path) -> list[dict[str, Any]]:
    """Read a launch description: ``nodes: [{package, executable, name?, params_files?, params?, args?,
    remappings?}]``. Relative params files are resolved against the launch file's folder."""
    spec = yaml.safe_load(Path(path).read_text()) or {}
    nodes = spec.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise ValueError(f"{path}: expected a non-empty 'nodes' list")
    out = []
    for i, entry in enumerate(nodes):
        if not isinstance(entry, dict) or not {"package", "executable"} <= entry.keys():
            raise ValueError(f"{path}: node #{i} needs 'package' and 'executable'")
        files = [str((Path(path).parent / f).resolve()) for f in entry.get("params_files", [])]
        out.append({**entry, "params_files": files})
    return out


def launch_main(argv: Sequence[str] | None = None) -> int:
    """``glassloc_launch FILE.yaml``: start every node of a launch file, stop them all on Ctrl-C or when one dies."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="glassloc_launch", description=launch_main.__doc__)
    parser.add_argument("launch_file", type=Path)
    parser.add_argument("--log-dir", type=Path, default=Path("log/launch"))
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:  # ROS arguments belong to the launched nodes' files, not to the launcher
        argv = argv[: argv.index("--ros-args")]
    args = parser.parse_args(argv)
    domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    procs = []
    _stop_on_signals()
    try:
        for entry in load_launch_file(args.launch_file):
            proc = NodeProcess(
                entry["package"],
                entry["executable"],
                log_dir=args.log_dir,
                domain_id=domain_id,
                name=entry.get("name"),
                params=entry.get("params"),
                params_files=entry["params_files"],
                remappings=entry.get("remappings"),
                extra_args=entry.get("args", []),
            )
            procs.append(proc)
            print(f"[launch] started {proc.name} (pid {proc.process.pid}), log {proc.log_path}", flush=True)
        while all(p.alive() for p in procs):
            time.sleep(0.2)
        dead = [p for p in procs if not p.alive()]
        for p in dead:
            print(
                f"[launch] {p.name} exited with {p.process.returncode}; stopping the others\n{p.log_text()[-2000:]}",
                file=sys.stderr,
            )
        return 1
    except KeyboardInterrupt:
        return 0
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):  # stopping now: a second signal must not cut it short
            signal.signal(sig, signal.SIG_IGN)
        for p in reversed(procs):
            p.stop()


def _interrupt(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _stop_on_signals() -> None:
    """SIGINT and SIGTERM both stop the launched nodes.

    Why both, and why set SIGINT explicitly: a process started in the background of a non-interactive shell
    (``cmd &`` in a CI script) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler. The
    launcher's SIGINT did nothing, the test harness escalated to SIGTERM, which killed the launcher without its
    cleanup, and its nodes (each in its own session) lived on, publishing on a domain id a later test reused.
    """
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
