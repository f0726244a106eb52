"""Graph test: lytro_emulator --scene --ros renders at the FK pose from /joint_states; the driver stamps it."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from test_graph_lytro import start_emulator

from glassloc_msgs.srv import Capture
from glassloc_ros.arm import ARM_JOINTS, camera_pose
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.lytro.quality import psnr_db
from glassloc_ros.nodes.conversions import lightfield_from_msg, ns_to_stamp
from glassloc_sim.lytro_emulator.scene_source import BRIDGE_BASE_XYZ_YAW, base_pose
from glassloc_sim.render import render_lightfield
from glassloc_sim.scenes import load_scene

pytestmark = pytest.mark.graph

Q_LEFT = [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646]  # config/fetch_bridge.yaml


def test_scene_capture_at_the_joint_state_pose(graph, tmp_path, request):
    scene = request.config.rootpath / "config" / "scenes" / "scene_e.yaml"
    _, port = start_emulator(graph, "--grid", "3", "--scene", str(scene), "--ros", "--spp", "2", "--seed", "5")
    T_world_base = base_pose(BRIDGE_BASE_XYZ_YAW)
    x, y, z, yaw = BRIDGE_BASE_XYZ_YAW
    graph.start(
        "glassloc_ros", "lytro_driver",
        params={"host": "127.0.0.1", "port": port, "save_dir": str(tmp_path), "encoding": "32FC3", "pose_wait_s": 5.0,
                "io_timeout_s": 120.0,  # the emulator renders while the camera "exposes": a loaded CPU is slow
                "T_world_base": [x, y, z, 0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))]},
    )  # fmt: skip
    # This process plays the Fetch bridge: the arm holds still at the 'left' viewpoint, 100 Hz joint states.
    pub = graph.node.create_publisher(JointState, "/joint_states", 10)

    def publish() -> None:
        msg = JointState(name=list(ARM_JOINTS), position=Q_LEFT)
        msg.header.stamp = ns_to_stamp(graph.node.get_clock().now().nanoseconds)
        pub.publish(msg)

    timer = graph.node.create_timer(0.01, publish)
    graph.wait_for_service("/lytro_driver/capture", Capture, timeout=30)
    # Matched (not just discovered) subscriptions, and a moment of joint states, before the trigger.
    graph.spin_until(lambda: pub.get_subscription_count() >= 2, 30, "emulator and driver on /joint_states")
    settle = time.monotonic() + 0.5
    graph.spin_until(lambda: time.monotonic() > settle, 5, "joint states flowing")
    res = graph.call(Capture, "/lytro_driver/capture", Capture.Request(label="left"), timeout=120)
    graph.node.destroy_timer(timer)
    assert res.success, res.message + graph.logs()
    lf = lightfield_from_msg(res.light_field)
    T_fk = T_world_base @ camera_pose(list(ARM_JOINTS), Q_LEFT)
    np.testing.assert_allclose(lf.T_world_cam, T_fk, atol=1e-6)  # the message carries float64 poses
    cam = LightFieldCamera(width=32, height=32, fx=44.0, fy=44.0, cx=15.5, cy=15.5, grid=3)
    assert lf.camera == cam
    direct, _ = render_lightfield(load_scene(scene), cam, T_fk, spp=2, seed=5, ground_truth=False)

    def smooth(img: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(img, (0, 0), 1.0)[4:-4, 4:-4]

    assert psnr_db(smooth(lf.views[1, 1]), smooth(direct.views[1, 1])) > 30.0
