"""Graph test harness: nodes from ``install/`` as separate processes on a private, loopback-only DDS domain.

The test process joins the same domain with its own rclpy Context, so it can call services, publish and
subscribe exactly as a task planner would. Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
domain id that no other concurrent harness holds (a lock file per id), and everything is torn down on exit.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from glassloc_ros.launcher import NodeProcess, loopback_env

_LOCK_DIR = Path(tempfile.gettempdir()) / "glassloc-ros-domains"
# Domain ids 1..100 map to DDS ports well inside the valid range; 0 (the default) is left to users.
_DOMAIN_RANGE = range(1, 101)
TRACEBACK = "Traceback (most recent call last)"


class GraphError(RuntimeError):
    """A node died, or a service/topic did not appear or answer in time. The message includes node logs."""


class DomainLease:
    """Hold an exclusive lock on one ROS_DOMAIN_ID for as long as a harness lives."""

    def __init__(self) -> None:
        _LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(_DOMAIN_RANGE)
        random.Random(os.getpid() ^ time.monotonic_ns()).shuffle(ids)
        for domain_id in ids:
            f = (_LOCK_DIR / f"{domain_id}.lock").open("w")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.close()
                continue
            self.domain_id, self._file = domain_id, f
            return
        raise GraphError("no free ROS_DOMAIN_ID in 1..100: too many concurrent graph tests")

    def release(self) -> None:
        fcntl.flock(self._file, fcntl.LOCK_UN)
        self._file.close()


class GraphHarness:
    """Run nodes as processes and talk to them from the test process. Use as a context manager."""

    def __init__(self, log_dir: Path, *, node_name: str = "graph_test_client") -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._node_name = node_name
        self.processes: list[NodeProcess] = []
        self._clients: dict[tuple[type, str], Any] = {}
        self.service_settle_s = 0.5

    def __enter__(self) -> GraphHarness:
        self._lease = DomainLease()
        self.domain_id = self._lease.domain_id
        self._saved_env = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        os.environ.update({k: v for k, v in loopback_env(self.domain_id).items() if k in self._saved_env})
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = Node(self._node_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        return self

    def __exit__(self, exc_type, *exc: object) -> None:
        try:
            for proc in reversed(self.processes):
                proc.stop()
            if exc_type is None:
                self.check_clean_shutdown()
        finally:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
            self._lease.release()
            for key, value in self._saved_env.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value

    # ----------------------------------------------------------------------------------------- processes
    def start(
        self,
        package: str,
        executable: str,
        *,
        name: str | None = None,
        params: Mapping[str, Any] | None = None,
        params_files: Sequence[str | Path] = (),
        remappings: Mapping[str, str] | None = None,
        extra_args: Sequence[str] = (),
        oneshot: bool = False,
    ) -> NodeProcess:
        """Start ``install/<package>/lib/<package>/<executable>`` on this harness's domain.

        A ``oneshot`` process (a recorder with a message limit, a player) may exit with status 0; any other exit
        of any process fails the next wait with its log.
        """
        proc = NodeProcess(
            package,
            executable,
            log_dir=self.log_dir,
            domain_id=self.domain_id,
            name=name,
            params=params,
            params_files=params_files,
            remappings=remappings,
            extra_args=extra_args,
        )
        proc.oneshot = oneshot
        self.processes.append(proc)
        return proc

    def check_clean_shutdown(self) -> None:
        """GraphError naming every stopped node whose log holds a Python traceback: a node must stop on SIGINT
        without one (a thread that publishes after the context is shut down, say). Run at the harness's exit."""
        bad = [p for p in self.processes if not p.alive() and TRACEBACK in p.log_path.read_text(errors="replace")]
        if bad:
            names = ", ".join(p.name for p in bad)
            logs = "\n".join(f"----- {p.name} -----\n{p.log_path.read_text(errors='replace')[-4000:]}" for p in bad)
            raise GraphError(f"traceback in the log of {names}\n{logs}")

    def logs(self, tail: int = 4000) -> str:
        """The last ``tail`` characters of every node's log, for failure messages."""
        return "\n".join(f"----- {p.name} (pid {p.process.pid}) -----\n{p.log_text()[-tail:]}" for p in self.processes)

    def _check_alive(self) -> None:
        dead = [p for p in self.processes if not p.alive() and not (p.oneshot and p.process.returncode == 0)]
        if dead:
            names = ", ".join(f"{p.name} (exit {p.process.returncode})" for p in dead)
            raise GraphError(f"node process died: {names}\n{self.logs()}")

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin the test node until ``predicate()`` holds; GraphError with logs on timeout or a dead node."""
        deadline = time.monotonic() + timeout
        while not predicate():
            self._check_alive()
            if time.monotonic() > deadline:
                raise GraphError(f"timed out after {timeout:.0f} s waiting for {what}\n{self.logs()}")
            self.executor.spin_once(timeout_sec=0.05)

    # ------------------------------------------------------------------------------------------ services
    def wait_for_service(self, name: str, srv_type: type, timeout: float = 30.0) -> Any:
        """Wait until service ``name`` is served; returns the (cached) client.

        A new client is ready as soon as the server's request reader is matched, but the server's reply writer
        may not have matched this client's reply reader yet, and Fast DDS then drops the first response. So a new
        client waits a short settling time after it first sees the service.
        """
        key = (srv_type, name)
        client = self._clients.get(key)
        if client is None:
            client = self.node.create_client(srv_type, name)
        if client.service_is_ready() and key in self._clients:
            return client
        self.spin_until(client.service_is_ready, timeout, f"service {name}")
        settle = time.monotonic() + self.service_settle_s
        self.spin_until(lambda: time.monotonic() > settle, timeout, f"service {name} to settle")
        self._clients[key] = client
        return client

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 60.0) -> Any:
        """Call service ``name`` and return its response."""
        client = self.wait_for_service(name, srv_type, timeout)
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"response of {name}")
        return future.result()

    # -------------------------------------------------------------------------------------------- topics
    def wait_for_messages(
        self,
        topic: str,
        msg_type: type,
        count: int = 1,
        timeout: float = 30.0,
        *,
        qos: QoSProfile | None = None,
        raw: bool = False,
    ) -> list[Any]:
        """Subscribe to ``topic`` and collect ``count`` messages (serialized bytes when ``raw``)."""
        received: list[Any] = []
        qos = qos or QoSProfile(depth=max(10, count), reliability=ReliabilityPolicy.RELIABLE)
        sub = self.node.create_subscription(msg_type, topic, received.append, qos, raw=raw)
        try:
            self.spin_until(lambda: len(received) >= count, timeout, f"{count} message(s) on {topic}")
        finally:
            self.node.destroy_subscription(sub)
        return received[:count]

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout: float = 30.0) -> None:
        self.spin_until(lambda: self.node.count_subscribers(topic) >= count, timeout, f"a subscriber on {topic}")

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 30.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout, f"a publisher on {topic}")
