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


class LaunchFileError(ValueError):
    """A launch file that cannot be used; the message names the file and the problem on one line."""


NODE_KEYS = ("package", "executable", "name", "params_files", "params", "args", "remappings")


def load_launch_file(path: str | Path) -> list[dict[str, Any]]:
    """Read and check a launch description.

    The file holds either a list of node entries or a mapping with the one key ``nodes`` whose value is that list.
    An entry is ``{package, executable, name?, params_files?, params?, args?, remappings?}``: strings for
    ``package``, ``executable`` and ``name``; a list of paths for ``params_files`` (relative ones are resolved
    against the launch file's folder and must exist); a mapping for ``params`` (written to a params file for the
    node) and for ``remappings`` (``from: to``); a list of command-line arguments for ``args`` (given before
    ``--ros-args``). Returns the entries with ``params_files`` as absolute paths and the optional keys filled in.

    Raises
    ------
    LaunchFileError
        The file cannot be read, is not YAML, or an entry has a missing, unknown or wrongly typed key.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LaunchFileError(f"{path}: cannot read the launch file ({exc.strerror or exc})") from None
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise LaunchFileError(f"{path}: not valid YAML{where}: {problem}") from None
    if isinstance(spec, dict):
        unknown = sorted(str(k) for k in spec if k != "nodes")
        if unknown:
            raise LaunchFileError(f"{path}: unknown top-level key(s) {unknown}; the only key is 'nodes'")
        nodes = spec.get("nodes")
    else:
        nodes = spec
    if not isinstance(nodes, list) or not nodes:
        raise LaunchFileError(
            f"{path}: expected a non-empty list of nodes (top level, or under 'nodes:'), got {_type_name(nodes)}"
        )
    return [_check_entry(path, i, entry) for i, entry in enumerate(nodes)]


def _type_name(value: object) -> str:
    return "nothing" if value is None else f"a {type(value).__name__}"


def _check_entry(path: Path, index: int, entry: object) -> dict[str, Any]:
    where = f"{path}: node #{index}"
    if not isinstance(entry, dict):
        raise LaunchFileError(f"{where}: expected a mapping with 'package' and 'executable', got {_type_name(entry)}")
    unknown = sorted(str(k) for k in entry if k not in NODE_KEYS)
    if unknown:
        raise LaunchFileError(f"{where}: unknown key(s) {unknown}; known: {list(NODE_KEYS)}")
    for key in ("package", "executable"):
        if key not in entry:
            raise LaunchFileError(f"{where}: missing '{key}'")
    for key in ("package", "executable", "name"):
        if key in entry and (not isinstance(entry[key], str) or not entry[key]):
            raise LaunchFileError(f"{where}: '{key}' must be a non-empty string, got {entry[key]!r}")
    where = f"{path}: node #{index} ({entry.get('name') or entry['executable']})"
    files = entry.get("params_files", [])
    if not isinstance(files, list) or not all(isinstance(f, str) and f for f in files):
        raise LaunchFileError(f"{where}: 'params_files' must be a list of paths, got {files!r}")
    resolved = []
    for f in files:
        file = (path.parent / f).resolve()
        if not file.is_file():
            raise LaunchFileError(f"{where}: params file '{f}' not found (looked for {file})")
        resolved.append(str(file))
    params = entry.get("params", {})
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise LaunchFileError(f"{where}: 'params' must be a mapping of parameter names to values, got {params!r}")
    remappings = entry.get("remappings", {})
    if not isinstance(remappings, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in remappings.items()
    ):
        raise LaunchFileError(f"{where}: 'remappings' must be a mapping of names to names, got {remappings!r}")
    args = entry.get("args", [])
    if not isinstance(args, list) or not all(
        isinstance(a, str | int | float) and not isinstance(a, bool) for a in args
    ):
        raise LaunchFileError(f"{where}: 'args' must be a list of strings, got {args!r}")
    return {
        "package": entry["package"],
        "executable": entry["executable"],
        "name": entry.get("name"),
        "params_files": resolved,
        "params": params,
        "remappings": remappings,
        "args": [str(a) for a in args],
    }


def launch_main(argv: Sequence[str] | None = None) -> int:
    """``glassloc_launch FILE.yaml``: start every node of a launch file, stop them all on Ctrl-C or when one dies.

    Exit codes: 0 after Ctrl-C or SIGTERM, 1 when a node exited on its own, 2 for a launch file that cannot be used
    (one line on stderr naming the problem; nothing is started).
    """
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="glassloc_launch", description=launch_main.__doc__.split("\n\n")[0])
    parser.add_argument("launch_file", type=Path)
    parser.add_argument("--log-dir", type=Path, default=Path("log/launch"))
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--ros-args" in argv:  # ROS arguments belong to the launched nodes' files, not to the launcher
        argv = argv[: argv.index("--ros-args")]
    args = parser.parse_args(argv)
    try:
        entries = load_launch_file(args.launch_file)
        for entry in entries:  # every executable is found before any node starts
            find_executable(entry["package"], entry["executable"])
    except (LaunchFileError, ExecutableNotFoundError) as exc:
        print(f"glassloc_launch: error: {exc}", file=sys.stderr)
        return 2
    domain = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
    if not domain.isdigit():
        print(f"glassloc_launch: error: ROS_DOMAIN_ID must be a number, got {domain!r}", file=sys.stderr)
        return 2
    domain_id = int(domain)
    procs = []
    stop_on_signals()
    try:
        for entry in entries:
            proc = NodeProcess(
                entry["package"],
                entry["executable"],
                log_dir=args.log_dir,
                domain_id=domain_id,
                name=entry["name"],
                params=entry["params"],
                params_files=entry["params_files"],
                remappings=entry["remappings"],
                extra_args=entry["args"],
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


def stop_on_signals() -> None:
    """SIGINT and SIGTERM both raise KeyboardInterrupt, so that the launched nodes are stopped (the launcher's
    ``finally``, a :class:`~glassloc_ros.testing.graph.GraphHarness` left by the exception; ``glassloc-bench``).

    Why both, and why set SIGINT explicitly: a process started in the background of a non-interactive shell
    (``cmd &`` in a CI script) inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler. The
    launcher's SIGINT did nothing, the test harness escalated to SIGTERM, which killed the launcher without its
    cleanup, and its nodes (each in its own session) lived on, publishing on a domain id a later test reused.
    """
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
