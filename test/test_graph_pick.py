"""Graph test: the executor's ``pick`` action over the node graph (processes from install/, loopback DDS).

fetch_bridge (empty table + tray) + arm_executor + lightfield_player (two tiny rendered light fields instead of
the Lytro emulator and Mitsuba) + dlv_builder (tiny workspace) + grasp_detector (an untrained tiny LeNet, as
test_graph_grasp.py): a goal runs every stage with feedback in order; an unknown viewpoint fails fast; a cancel
during a motion gives CANCELED and a second goal meanwhile is rejected; the node keeps serving afterwards.
The grasps of an untrained model on a textured plane are not real grasps: the test checks the plumbing and that
the result's code is one the sequence gives for what happened, not grasp quality.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState

from glassloc_msgs.action import Pick
from glassloc_msgs.srv import BuildVolume, DetectGrasps, MoveToViewpoint
from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.grasp import FeatureConfig, GraspClassifier
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.nodes.qos import FEEDBACK_QOS
from glassloc_ros.world import load_world

pytestmark = [pytest.mark.graph, pytest.mark.timeout(300)]

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)
BOX_MIN, BOX_MAX = [-0.05, -0.05, -0.01], [0.05, 0.05, 0.07]
BASE_XYZ_YAW = load_world().base_xyz_yaw  # config/world.yaml: base_link in the scene frame
STAGE_ORDER = ["moving_to_viewpoint", "capturing"] * 2 + ["building_volume", "detecting", "executing"]


def write_light_fields(folder):
    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    for i, eye in enumerate(([0.02, 0.08, 0.45], [0.02, -0.08, 0.45])):
        lf = render_lambertian(sc, cam, look_at(eye, [0, 0, 0]), capture_id=f"cap{i}")[0]
        lf.save(folder / f"cap{i}.npz")


def start(graph, tmp_path):
    (tmp_path / "lf").mkdir()
    write_light_fields(tmp_path / "lf")
    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    x, y, z, yaw = BASE_XYZ_YAW
    graph.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": 3.0})
    graph.start("glassloc_ros", "lightfield_player", params={"directory": str(tmp_path / "lf"), "encoding": "32FC3"})
    dlv = {"workspace_min": BOX_MIN, "workspace_max": BOX_MAX, "voxel_size_m": 0.005, "num_depths": 16}
    graph.start("glassloc_ros", "dlv_builder", params=dlv)
    graph.start("glassloc_ros", "grasp_detector", params={
        "model_path": str(model), "cuboid_size_m": list(TINY.size_m), "cuboid_points": list(TINY.points),
        "image_size": TINY.image_size, "particles": 20, "iterations": 2, "min_score": 0.0, "max_grasps": 5,
        "table_height_m": 0.0, "workspace_min": [-0.04, -0.04, 0.0], "workspace_max": [0.04, 0.04, 0.06],
    })  # fmt: skip
    graph.start("glassloc_ros", "arm_executor", params={
        "velocity_scale": 1.0, "object_poses_topic": "sim/object_poses",
        "capture_service": "/lightfield_player/capture", "service_wait_s": 2.0,
        "base_pose_source": "parameter",
        "T_world_base": [x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)],
    })  # fmt: skip
    for name, srv in (("/dlv_builder/build_volume", BuildVolume), ("/grasp_detector/detect_grasps", DetectGrasps),
                      ("/arm_executor/move_to_viewpoint", MoveToViewpoint)):  # fmt: skip
        graph.wait_for_service(name, srv, timeout=120)
    client = ActionClient(graph.node, Pick, "/arm_executor/pick", feedback_sub_qos_profile=FEEDBACK_QOS)
    graph.spin_until(client.server_is_ready, 60, "the /arm_executor/pick action server")
    graph.wait_for_messages("/joint_states", JointState, count=1, timeout=30)
    return client


def settle(graph, feedback):
    """Feedback is a topic, the result a service: wait for the last line, which always ends a stage."""
    graph.spin_until(lambda: feedback and not feedback[-1].detail.endswith(": started"), 10, "the last feedback")


def send(graph, client, goal, feedback):
    """Send a goal, return its goal handle (accepted or not)."""
    fut = client.send_goal_async(goal, feedback_callback=lambda m: feedback.append(m.feedback))
    graph.spin_until(fut.done, 30, "the pick goal response")
    return fut.result()


def result_of(graph, handle, timeout):
    fut = handle.get_result_async()
    graph.spin_until(fut.done, timeout, "the pick result")
    return fut.result()


def test_pick_action_stages_errors_and_cancel(graph, tmp_path):
    client = start(graph, tmp_path)

    # An unknown viewpoint fails at once, before anything moves.
    t0 = time.monotonic()
    fb: list = []
    handle = send(graph, client, Pick.Goal(viewpoint_names=["left", "nowhere"]), fb)
    assert handle.accepted
    bad = result_of(graph, handle, 30)
    assert bad.status == GoalStatus.STATUS_ABORTED
    assert bad.result.error_code == Pick.Result.CAPTURE_FAILED and not bad.result.success
    assert "unknown viewpoint(s) 'nowhere'" in bad.result.message and "left, right, centre" in bad.result.message
    assert time.monotonic() - t0 < 10 and fb == []

    # A full goal: every stage in order, progress never decreasing, a result code that fits the last stage.
    fb = []
    handle = send(graph, client, Pick.Goal(viewpoint_names=["left", "right"], max_attempts=2), fb)
    assert handle.accepted
    res = result_of(graph, handle, 200)
    settle(graph, fb)
    starts = [f.stage for f in fb if f.detail.endswith(": started")]
    assert starts[:7] == STAGE_ORDER, [(f.stage, f.detail) for f in fb]
    ends = [f for f in fb if not f.detail.endswith(": started")]
    assert all(": ok: " in f.detail for f in ends if f.stage != "executing"), [f.detail for f in ends]
    progress = [f.progress for f in fb]
    assert all(b >= a for a, b in itertools.pairwise(progress)) and 0 <= progress[0] <= progress[-1] <= 1
    r = res.result
    assert r.error_code in (Pick.Result.NONE, Pick.Result.EXECUTION_FAILED), r.message
    assert 1 <= r.attempts <= 2
    if r.error_code == Pick.Result.NONE:
        assert res.status == GoalStatus.STATUS_SUCCEEDED and r.success and progress[-1] == 1.0
    else:
        assert res.status == GoalStatus.STATUS_ABORTED and not r.success
        assert r.message.startswith(("the executor refused all", "executing grasp")), r.message

    # A cancel while the arm moves: CANCELED; a goal sent meanwhile is rejected (one pick at a time).
    fb = []
    handle = send(graph, client, Pick.Goal(viewpoint_names=["centre", "left"]), fb)
    assert handle.accepted
    graph.spin_until(lambda: any(f.stage == "moving_to_viewpoint" for f in fb), 30, "the first move's feedback")
    other = send(graph, client, Pick.Goal(viewpoint_names=["right"]), [])
    assert not other.accepted
    moving: list = []
    sub = graph.node.create_subscription(
        JointState, "/joint_states", lambda m: moving.append(max(abs(v) for v in m.velocity[:8]) > 0.05), 10
    )
    graph.spin_until(lambda: any(moving), 30, "the arm moving towards 'centre'")
    graph.node.destroy_subscription(sub)
    cancel = handle.cancel_goal_async()
    graph.spin_until(cancel.done, 30, "the cancel response")
    assert len(cancel.result().goals_canceling) == 1
    res = result_of(graph, handle, 60)
    settle(graph, fb)
    assert res.status == GoalStatus.STATUS_CANCELED and res.result.error_code == Pick.Result.CANCELED
    assert res.result.message.startswith("canceled while"), res.result.message
    assert not any(f.stage == "building_volume" for f in fb)  # stopped during the viewpoints
    js = graph.wait_for_messages("/joint_states", JointState, count=3, timeout=10)
    assert max(abs(v) for v in js[-1].velocity[:8]) < 0.05  # the arm was stopped, not left moving

    # Still serving: the arm takes requests and a new pick goal is accepted and runs.
    r = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint", MoveToViewpoint.Request(viewpoint_name="right"),
                   timeout=60)  # fmt: skip
    assert r.success, r.message
    handle = send(graph, client, Pick.Goal(viewpoint_names=["right", "nowhere"]), [])
    assert handle.accepted and result_of(graph, handle, 30).result.error_code == Pick.Result.CAPTURE_FAILED

    # The commander's pick verb: a goal that captures at one viewpoint, cancelled by the commander meanwhile.
    from glassloc_ros.commander import GlassLocCommander, TaskResult

    arm = GlassLocCommander(graph.node)
    assert arm.wait_until_ready(30)
    lines: list = []
    arm.pick(["left"], feedback_callback=lines.append)
    graph.spin_until(lambda: any(f.stage == "capturing" for f in lines), 60, "the commander's pick capturing")
    arm.cancel()
    graph.spin_until(arm.is_done, 60, "the commander's cancelled pick")
    assert arm.result() is TaskResult.CANCELED, arm.message()
    settle(graph, lines)
    assert arm.response().error_code == Pick.Result.CANCELED and arm.feedback() in lines

    # The command line: one goal with feedback lines and the result; Ctrl-C cancels it.
    env = dict(os.environ, ROS_DOMAIN_ID=str(graph.domain_id))
    cmd = [sys.executable, "-m", "glassloc_ros.commander", "pick", "--viewpoints"]
    bad = subprocess.run([*cmd, "nowhere"], env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "result: FAILED (CAPTURE_FAILED" in bad.stdout, bad.stdout + bad.stderr
    # Ctrl-C once the command line itself printed the goal's first stage (the executor logging it is earlier:
    # the feedback still has to reach the command line's process).
    cli = subprocess.Popen([*cmd, "centre"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    printed: list[str] = []
    reader = threading.Thread(target=lambda: printed.extend(iter(cli.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        graph.spin_until(lambda: any("moving_to_viewpoint: centre: started" in line for line in printed), 60,
                         "the command line printing its goal moving")  # fmt: skip
        cli.send_signal(signal.SIGINT)
        cli.wait(timeout=60)
        reader.join(timeout=10)
    finally:
        if cli.poll() is None:
            cli.kill()
    out = "".join(printed)
    assert cli.returncode == 130 and "Ctrl-C: cancelling the pick goal" in out, out
    assert "result: CANCELED (CANCELED" in out, out
    assert all(p.alive() for p in graph.processes)


def test_missing_service_is_a_clear_failure_not_a_hang(graph):
    """No capture service at all: the pick moves to the viewpoint, then fails CAPTURE_FAILED naming the service."""
    graph.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": 3.0})
    graph.start("glassloc_ros", "arm_executor", params={"velocity_scale": 1.0, "service_wait_s": 1.0,
                                                        "capture_service": "/no_such_camera/capture"})  # fmt: skip
    client = ActionClient(graph.node, Pick, "/arm_executor/pick", feedback_sub_qos_profile=FEEDBACK_QOS)
    graph.spin_until(client.server_is_ready, 60, "the /arm_executor/pick action server")
    graph.wait_for_messages("/joint_states", JointState, count=1, timeout=30)
    fb: list = []
    handle = send(graph, client, Pick.Goal(viewpoint_names=["centre"]), fb)
    res = result_of(graph, handle, 120)
    settle(graph, fb)
    assert res.result.error_code == Pick.Result.CAPTURE_FAILED
    assert "/no_such_camera/capture is not available (waited 1 s)" in res.result.message, res.result.message
    assert [f.stage for f in fb] == ["moving_to_viewpoint", "moving_to_viewpoint", "capturing", "capturing"]
