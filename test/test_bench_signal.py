"""Graph test: ``glassloc-bench protocol`` stopped with SIGTERM takes its node graph down with it.

Before, SIGTERM killed the benchmark without its cleanup and its six node processes (each in a session of its
own) lived on, holding their logs open and publishing on the benchmark's domain. A node that still holds a file
under the benchmark's work folder open is one of them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from glassloc_ros.arm.description import config_dir

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]


def _holding(folder: Path) -> list[int]:
    """Pids of the processes with a file under ``folder`` open."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if any(os.readlink(fd).startswith(str(folder)) for fd in (proc / "fd").iterdir()):
                pids.append(int(proc.name))
        except OSError:  # gone, or not ours
            continue
    return pids


def test_sigterm_stops_the_benchmark_and_its_graph(tmp_path):
    work = tmp_path / "work"
    cmd = [sys.executable, "-m", "glassloc_sim.bench", "protocol", "--perception", "random", "--runs", "1",
           "--scenes", str(config_dir() / "scenes" / "scene_d.yaml"), "--work", str(work),
           "--out", str(tmp_path / "protocol.json")]  # fmt: skip
    with open(tmp_path / "bench.log", "wb") as log:
        bench = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    try:
        ready = work / "random" / "scene_d" / "run0" / "logs" / "arm_executor.log"
        deadline = time.monotonic() + 180
        while not (ready.is_file() and "arm executor ready" in ready.read_text(errors="replace")):
            assert bench.poll() is None, (tmp_path / "bench.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the graph did not come up"
            time.sleep(0.5)
        assert len(_holding(work)) >= 6  # the graph's nodes write their logs there
        bench.send_signal(signal.SIGTERM)
        assert bench.wait(timeout=90) == 130, (tmp_path / "bench.log").read_text()[-3000:]
        deadline = time.monotonic() + 30
        while _holding(work) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not _holding(work), "node processes outlived the benchmark"
        assert not (tmp_path / "protocol.json").exists()
        assert "stopped" in (tmp_path / "bench.log").read_text()
    finally:
        if bench.poll() is None:
            bench.kill()
        for pid in _holding(work):
            os.kill(pid, signal.SIGKILL)
