"""Graph test: fetch_bridge (pybullet) + arm_executor as processes over Fast DDS (loopback only)."""

import itertools

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from glassloc_msgs.msg import ArmState
from glassloc_msgs.srv import ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_ros.nodes.conversions import matrix_to_pose, pose_to_matrix

pytestmark = pytest.mark.graph


def _start(graph, rtf=2.0):
    graph.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": rtf})
    graph.start("glassloc_ros", "arm_executor", params={"velocity_scale": 1.0})
    graph.wait_for_service("/arm_executor/move_to_viewpoint", MoveToViewpoint, timeout=60)
    graph.wait_for_service("/arm_executor/execute_grasp", ExecuteGrasp, timeout=60)


def test_move_to_viewpoint_and_failures(graph):
    _start(graph)
    js = graph.wait_for_messages("/joint_states", JointState, count=5, timeout=30)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in js]
    assert all(b > a for a, b in itertools.pairwise(stamps))  # stamped, increasing

    res = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint",
                     MoveToViewpoint.Request(viewpoint_name="right"), timeout=120)  # fmt: skip
    assert res.success, res.message
    T_goal = load_viewpoints()["right"]
    T = pose_to_matrix(res.reached_camera_pose.pose)
    assert np.linalg.norm(T[:3, 3] - T_goal[:3, 3]) < 0.01
    # the bridge's own joint state agrees: FK of the published state is where the executor says
    js = graph.wait_for_messages("/joint_states", JointState, count=1, timeout=10)[-1]
    T_js = FetchKinematics().camera_pose(FetchKinematics().arm_vector(js.name, js.position))
    assert np.linalg.norm(T_js[:3, 3] - T_goal[:3, 3]) < 0.01

    bad = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint",
                     MoveToViewpoint.Request(viewpoint_name="nowhere"))  # fmt: skip
    assert not bad.success and bad.error_code == MoveToViewpoint.Response.UNKNOWN_VIEWPOINT

    far = MoveToViewpoint.Request()
    T_far = np.eye(4)
    T_far[:3, 3] = [3.0, 0.0, 1.0]
    far.camera_pose.pose = matrix_to_pose(T_far)
    r = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint", far)
    assert not r.success and r.error_code == MoveToViewpoint.Response.UNREACHABLE, r.message

    nan = ExecuteGrasp.Request()
    nan.grasp.pose.position.x = float("nan")
    nan.grasp.width_m = 0.05
    r = graph.call(ExecuteGrasp, "/arm_executor/execute_grasp", nan)
    assert not r.success and r.error_code == ExecuteGrasp.Response.INVALID_REQUEST

    states = graph.wait_for_messages("/arm_executor/state", ArmState, count=1, timeout=10)
    assert states[-1].state in (ArmState.IDLE, ArmState.ERROR)


def test_grasp_on_empty_air_fails_with_gripper_empty(graph):
    _start(graph, rtf=3.0)
    G = np.eye(4)
    G[:3, 0] = [0.966, 0.0, -0.259]  # 15 deg down, like the ground-truth grasps
    G[:3, 2] = [0.0, 1.0, 0.0]
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
    G[:3, 3] = [0.74, -0.03, 0.79]
    req = ExecuteGrasp.Request()
    req.grasp_frame.frame_id = "base_link"
    req.grasp.pose = matrix_to_pose(G)
    req.grasp.width_m = 0.07
    r = graph.call(ExecuteGrasp, "/arm_executor/execute_grasp", req, timeout=180)
    assert not r.success
    assert r.error_code == ExecuteGrasp.Response.GRIPPER_EMPTY, r.message


def test_commander_moves_and_cancels(graph):
    from glassloc_ros.commander import GlassLocCommander, TaskResult

    _start(graph, rtf=1.0)
    arm = GlassLocCommander(graph.node)
    assert arm.wait_until_ready(30)
    arm.move_to_viewpoint("centre")
    graph.spin_until(arm.is_done, 120, "move to 'centre'")
    assert arm.result() is TaskResult.SUCCEEDED, arm.message()
    arm.move_to_viewpoint("left")
    t0 = graph.node.get_clock().now()
    while (graph.node.get_clock().now() - t0).nanoseconds < 1.5e9:
        graph.executor.spin_once(timeout_sec=0.05)
    arm.cancel()
    graph.spin_until(arm.is_done, 60, "cancelled move")
    assert arm.result() is TaskResult.CANCELED
    assert arm.response().error_code == MoveToViewpoint.Response.ABORTED, arm.message()
    js = graph.wait_for_messages("/joint_states", JointState, count=3, timeout=10)
    assert max(abs(v) for v in js[-1].velocity[:8]) < 0.05  # halted
