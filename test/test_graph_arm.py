"""Graph test: fetch_bridge (pybullet) + arm_executor as processes over Fast DDS (loopback only)."""

import itertools

import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from glassloc_msgs.msg import ArmState
from glassloc_msgs.srv import ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_ros.nodes.conversions import matrix_to_pose, pose_to_matrix

pytestmark = pytest.mark.graph


def _start(graph, rtf=2.0, bridge=None, executor=None):
    graph.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": rtf, **(bridge or {})})
    graph.start("glassloc_ros", "arm_executor", params={"velocity_scale": 1.0, **(executor or {})})
    graph.wait_for_service("/arm_executor/move_to_viewpoint", MoveToViewpoint, timeout=60)
    graph.wait_for_service("/arm_executor/execute_grasp", ExecuteGrasp, timeout=60)


def test_move_to_viewpoint_and_failures(graph):
    """Under use_sim_time on both nodes: the bridge's /clock drives the stamps and the executor's waits."""
    _start(graph, bridge={"use_sim_time": True}, executor={"use_sim_time": True})
    clocks = graph.wait_for_messages("/clock", Clock, count=5, timeout=30)
    t = [c.clock.sec + c.clock.nanosec * 1e-9 for c in clocks]
    assert all(b > a for a, b in itertools.pairwise(t)) and t[-1] < 1e5  # sim time from 0, not the epoch
    js = graph.wait_for_messages("/joint_states", JointState, count=5, timeout=30)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in js]
    assert all(b > a for a, b in itertools.pairwise(stamps))  # stamped, increasing
    assert abs(stamps[-1] - t[-1]) < 5.0  # with sim time

    res = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint",
                     MoveToViewpoint.Request(viewpoint_name="right"), timeout=120)  # fmt: skip
    assert res.success, res.message
    stamp = res.reached_camera_pose.header.stamp
    assert 0 < stamp.sec + stamp.nanosec * 1e-9 < 1e5  # the executor's clock (its waits too) is sim time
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


def _poses_in_base(msg: MarkerArray) -> dict[str, np.ndarray]:
    """Ground-truth object frames (id 0 markers) in base_link, from the bridge's world-frame markers."""
    T_world = {m.ns: pose_to_matrix(m.pose) for m in msg.markers if m.id == 0}
    T_base_world = np.linalg.inv(T_world.pop("base_link"))
    return {k: T_base_world @ T for k, T in T_world.items()}


def test_execute_grasp_picks_a_cup_into_the_tray(graph, tmp_path):
    """Bridge + executor from install/: a ground-truth grasp of the short cup (the sim's grasp function) is
    planned by the node against the bridge's object shapes (carried object attached, tray candidates) and
    executed; the bridge's ground truth then has the cup upright in the tray."""
    from glassloc_sim.bridge.pick import ground_truth_grasp
    from glassloc_sim.glassware import make_object
    from glassloc_sim.scenes.spec import ObjectSpec, Pose, SceneSpec, save_scene

    z0 = 0.0005 - make_object("short_cup").vertices[:, 2].min()
    scene = save_scene(SceneSpec("one_cup", [ObjectSpec("short_cup", Pose((0.03, 0.02, z0)), 1)]), tmp_path / "s.json")
    _start(graph, rtf=3.0, bridge={"scene_file": str(scene)}, executor={"object_poses_topic": "sim/object_poses"})
    res = graph.call(MoveToViewpoint, "/arm_executor/move_to_viewpoint",
                     MoveToViewpoint.Request(viewpoint_name="right"), timeout=120)  # fmt: skip
    assert res.success, res.message  # planned with the cup as an obstacle, from a capture viewpoint
    T_obj = _poses_in_base(graph.wait_for_messages("sim/object_poses", MarkerArray, count=1, timeout=30)[0])
    G, width, _ = ground_truth_grasp("short_cup", T_obj["short_cup_1"])
    req = ExecuteGrasp.Request()
    req.grasp_frame.frame_id = "base_link"
    req.grasp.pose = matrix_to_pose(G)
    req.grasp.width_m = width
    r = graph.call(ExecuteGrasp, "/arm_executor/execute_grasp", req, timeout=150)
    assert r.success, r.message
    assert "short_cup_1" in r.message  # the node found the grasped object among the bridge's shapes
    t0 = graph.node.get_clock().now()
    while (graph.node.get_clock().now() - t0).nanoseconds < 1.0e9:  # let it settle
        graph.executor.spin_once(timeout_sec=0.05)
    T_end = _poses_in_base(graph.wait_for_messages("sim/object_poses", MarkerArray, count=1, timeout=10)[0])
    p = T_end["short_cup_1"][:3, 3] - np.array([1.04, 0.0, 0.73])  # the scene's tray: bottom centre in base_link
    assert abs(p[0]) < 0.125 and abs(p[1]) < 0.175 and -0.01 < p[2] < 0.03, p  # inside, on its floor
    assert T_end["short_cup_1"][2, 2] > np.cos(np.radians(10))  # upright


def test_the_harness_fails_a_graph_whose_node_left_a_traceback(tmp_path):
    """Every graph test checks at its end that no node's log holds a traceback; here one does (a node that
    raised at start-up), and the harness names it."""
    from glassloc_ros.testing.graph import GraphError, GraphHarness

    with pytest.raises(GraphError, match="traceback in the log of fetch_bridge"), GraphHarness(tmp_path / "l") as g:
        proc = g.start("glassloc_sim", "fetch_bridge", params={"real_time_factor": -1.0})
        assert proc.process.wait(timeout=60) != 0
