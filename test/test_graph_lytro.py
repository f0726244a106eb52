"""Graph test: lytro_emulator (TCP on loopback) + lytro_driver (a separate ROS process) + this client."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.arm import ARM_JOINTS, camera_pose
from glassloc_ros.lytro.offline import load_capture
from glassloc_ros.nodes.conversions import lightfield_from_msg, ns_to_stamp
from glassloc_ros.nodes.lytro_driver import LIGHT_FIELD_QOS

pytestmark = pytest.mark.graph


def start_emulator(graph, *extra: str):
    emu = graph.start("glassloc_sim", "lytro_emulator", extra_args=["--port", "0", "--width", "32", *extra])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        m = re.search(r"LYTRO_EMULATOR_PORT=(\d+)", emu.log_text())
        if m:
            return emu, int(m.group(1))
        time.sleep(0.1)
    raise AssertionError(f"emulator did not report its port:\n{graph.logs()}")


# Failed intermittently ("no camera pose at the trigger time") until the nodes spun NodeExecutor: Jazzy's
# MultiThreadedExecutor (rclpy#1452) starved the driver's /joint_states callback during a capture (docs/lytro.md).
# A failure reports the streamer's largest publishing gap and the driver's buffer around the trigger.
def test_driver_captures_stamps_and_survives_camera_loss(graph, tmp_path):
    emu, port = start_emulator(graph)
    graph.start(
        "glassloc_ros",
        "lytro_driver",
        params={"host": "127.0.0.1", "port": port, "save_dir": str(tmp_path), "io_timeout_s": 2.0, "retries": 1,
                "encoding": "32FC3", "pose_wait_s": 5.0, "max_joint_gap_s": 0.5},
    )  # fmt: skip
    # This process plays the arm: /joint_states at 100 Hz of a moving arm, from a thread of its own so the
    # stream does not depend on how often the test's executor spins.
    pub = graph.node.create_publisher(JointState, "/joint_states", 200)
    names = list(ARM_JOINTS)

    def q_at(t: float) -> list[float]:
        return [0.3 + 0.2 * np.sin(0.25 * t + k) if n != "torso_lift_joint" else 0.1 for k, n in enumerate(names)]

    def publish() -> None:
        now = graph.node.get_clock().now().nanoseconds
        msg = JointState(name=names, position=q_at(now * 1e-9))
        msg.header.stamp = ns_to_stamp(now)
        pub.publish(msg)

    stop = threading.Event()

    sent: list[float] = []

    def stream() -> None:
        while not stop.wait(0.01):
            publish()
            sent.append(time.monotonic())

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    graph.wait_for_service("/lytro_driver/capture", Capture, timeout=30)
    # The driver must be receiving the arm's joint states before the trigger (discovery is asynchronous).
    graph.spin_until(lambda: pub.get_subscription_count() >= 1, 30, "the driver's /joint_states subscription")
    settle = time.monotonic() + 0.5
    graph.spin_until(lambda: time.monotonic() > settle, 5, "joint states flowing")
    resp = graph.call(Capture, "/lytro_driver/capture", Capture.Request(label="left", include_raw=True), timeout=60)
    gaps = np.diff(sent) if len(sent) > 1 else np.zeros(1)
    diag = f"\nstreamer: {len(sent)} sent, largest gap {gaps.max():.3f} s; threads {threading.enumerate()}\n"
    assert resp.success, resp.message + diag + graph.logs()
    lf = lightfield_from_msg(resp.light_field)
    assert lf.views.shape == (7, 7, 32, 32, 3)
    assert Path(resp.lfp_path).is_file() and Path(resp.lfp_path).read_bytes() == bytes(resp.light_field.lfp_data)
    # The pose is the FK of the arm at the trigger time (the arm moves slowly: within 1 mm).
    expected = camera_pose(names, q_at(lf.stamp_ns * 1e-9))
    assert np.linalg.norm(lf.T_world_cam[:3, 3] - expected[:3, 3]) < 1e-3
    # Beside the .lfp, the sidecar keeps what the message adds (pose, stamp): the folder decodes offline.
    again = load_capture(Path(resp.lfp_path).with_suffix(".json"))
    np.testing.assert_allclose(again.T_world_cam, lf.T_world_cam, atol=1e-12)  # the message holds a quaternion
    assert again.stamp_ns == lf.stamp_ns and again.capture_id == lf.capture_id
    np.testing.assert_allclose(again.views, lf.views, atol=1 / 255)  # the message carries rgb8
    published = graph.wait_for_messages("/light_field", LightFieldMsg, count=1, qos=LIGHT_FIELD_QOS)
    assert published[0].capture_id == resp.light_field.capture_id

    # The camera goes away: a clear failure, and the node keeps serving.
    graph.processes.remove(emu)
    emu.stop()
    for _ in range(2):
        bad = graph.call(Capture, "/lytro_driver/capture", Capture.Request(), timeout=60)
        assert not bad.success and "camera unreachable" in bad.message, bad.message
    stop.set()
    streamer.join(timeout=2)
