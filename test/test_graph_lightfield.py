"""Graph test: the installed lightfield_player serves a LightField across processes over Fast DDS."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.geometry import look_at
from glassloc_ros.launcher import find_executable, loopback_env
from glassloc_ros.lightfield import LightField, LightFieldCamera
from glassloc_ros.nodes.conversions import lightfield_from_msg
from glassloc_ros.nodes.lightfield_player import LIGHT_FIELD_QOS

pytestmark = pytest.mark.graph


def write_lightfields(directory, count=2):
    cam = LightFieldCamera(width=32, height=32, fx=50.0, fy=50.0, cx=15.5, cy=15.5, grid=3)
    rng = np.random.default_rng(1234)
    fields = []
    for i in range(count):
        lf = LightField(
            views=rng.random((3, 3, 32, 32, 3), dtype=np.float32),
            camera=cam,
            T_world_cam=look_at([0.1 * i, 0.0, 0.6], [0, 0, 0]),
            stamp_ns=1_000 + i,
            capture_id=f"cap{i}",
        )
        lf.save(directory / f"{i:03d}.npz")
        fields.append(lf)
    return fields


def test_player_serves_lightfields_over_service_and_topic(graph, tmp_path):
    fields = write_lightfields(tmp_path)
    graph.start("glassloc_ros", "lightfield_player", params={"directory": str(tmp_path), "encoding": "32FC3"})
    response = graph.call(Capture, "/lightfield_player/capture", Capture.Request(label="left"), timeout=60)
    assert response.success, response.message
    got = lightfield_from_msg(response.light_field)
    np.testing.assert_array_equal(got.views, fields[0].views)
    np.testing.assert_allclose(got.T_world_cam, fields[0].T_world_cam, atol=1e-12)
    assert got.capture_id == "cap0"

    # The published copy reaches a subscriber in this process too (transient-local keeps it for late joiners).
    published = graph.wait_for_messages("/light_field", LightFieldMsg, count=1, qos=LIGHT_FIELD_QOS)
    assert lightfield_from_msg(published[0]).capture_id == "cap0"

    second = graph.call(Capture, "/lightfield_player/capture", Capture.Request(), timeout=30)
    assert second.success and second.light_field.capture_id == "cap1"


def test_player_reports_bad_input_and_keeps_serving(graph, tmp_path):
    (tmp_path / "000.npz").write_bytes(b"not a light field")
    write_lightfields(tmp_path, count=1)  # 000.npz is overwritten; add a corrupt one after it
    (tmp_path / "001.npz").write_bytes(b"corrupt")
    graph.start("glassloc_ros", "lightfield_player", params={"directory": str(tmp_path), "loop": False})
    first = graph.call(Capture, "/lightfield_player/capture", Capture.Request())
    assert first.success
    bad = graph.call(Capture, "/lightfield_player/capture", Capture.Request())
    assert not bad.success and "cannot read" in bad.message
    done = graph.call(Capture, "/lightfield_player/capture", Capture.Request())
    assert not done.success and "loop is false" in done.message
    assert graph.processes[0].alive()


def test_launcher_starts_nodes_from_a_launch_file(graph, tmp_path):
    write_lightfields(tmp_path, count=1)
    params = tmp_path / "player.yaml"
    params.write_text(f"lightfield_player:\n  ros__parameters:\n    directory: '{tmp_path}'\n")
    launch = tmp_path / "graph.yaml"
    launch.write_text(
        "nodes:\n  - package: glassloc_ros\n    executable: lightfield_player\n    params_files: [player.yaml]\n"
    )
    graph.start("glassloc_ros", "glassloc_launch", extra_args=[str(launch), "--log-dir", str(tmp_path / "logs")])
    response = graph.call(Capture, "/lightfield_player/capture", Capture.Request(), timeout=60)
    assert response.success and response.light_field.capture_id == "cap0"


def test_launcher_stops_its_nodes_on_sigterm_even_with_sigint_ignored(graph, tmp_path):
    """A launcher started with SIGINT ignored (the background of a non-interactive shell) and stopped with SIGTERM
    still stops its nodes: none outlives it on the domain."""
    write_lightfields(tmp_path, count=1)
    (tmp_path / "player.yaml").write_text(f"lightfield_player:\n  ros__parameters:\n    directory: '{tmp_path}'\n")
    launch = tmp_path / "graph.yaml"
    launch.write_text(
        "nodes:\n  - package: glassloc_ros\n    executable: lightfield_player\n    params_files: [player.yaml]\n"
    )
    log = (tmp_path / "launch.log").open("wb")
    launcher = subprocess.Popen(
        [str(find_executable("glassloc_ros", "glassloc_launch")), str(launch), "--log-dir", str(tmp_path / "logs")],
        stdout=log, stderr=subprocess.STDOUT, env=loopback_env(graph.domain_id), start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )  # fmt: skip
    try:
        graph.wait_for_service("/lightfield_player/capture", Capture, timeout=60)
        started = re.search(r"started lightfield_player \(pid (\d+)\)", (tmp_path / "launch.log").read_text())
        assert started, (tmp_path / "launch.log").read_text()
        node_pid = int(started.group(1))
        os.killpg(launcher.pid, signal.SIGTERM)
        assert launcher.wait(timeout=30) == 0
        deadline = time.monotonic() + 10
        while _alive(node_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(node_pid), "the launched node outlived its launcher"
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
        log.close()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
