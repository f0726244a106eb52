"""In-process node tests (own rclpy Context): requests and parameter sets a careless task planner sends.

The arm executor's robot here is a joint-state publisher that holds the arm still: enough for requests refused
before planning, for a stop during a motion (the arm never reaches the goal, the stop ends the wait) and for a
robot that falls silent mid-motion (the publisher stops).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import ArmState
from glassloc_msgs.srv import BuildVolume, DetectGrasps, MoveToViewpoint
from glassloc_ros.arm import ARM_JOINTS, FINGER_JOINTS, FetchKinematics
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_ros.nodes.arm_executor import ArmExecutor
from glassloc_ros.nodes.conversions import matrix_to_pose, volume_to_msg
from glassloc_ros.nodes.dlv_builder import DLVBuilder
from glassloc_ros.nodes.lightfield_player import LightFieldPlayer
from glassloc_ros.nodes.lytro_driver import LytroDriver


class Spinner:
    """Nodes of one context spun by a MultiThreadedExecutor in a background thread."""

    def __init__(self, context, *nodes: Node) -> None:
        self.executor = MultiThreadedExecutor(num_threads=4, context=context)
        for n in nodes:
            self.executor.add_node(n)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(timeout=5)


def wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def result_of(future, timeout: float = 30.0):
    wait_for(future.done, timeout, "a response")
    return future.result()


class StillRobot(Node):
    """Publishes /joint_states of an arm that stays at ``q`` (fingers open) at 50 Hz while ``publishing`` is set."""

    def __init__(self, context, q: np.ndarray) -> None:
        super().__init__("still_robot", context=context)
        self.q = q
        self.publishing = threading.Event()
        self.publishing.set()
        self.pub = self.create_publisher(JointState, "/joint_states", 10)
        self.create_timer(0.02, self._tick)

    def _tick(self) -> None:
        if self.publishing.is_set():
            names = [*ARM_JOINTS, *FINGER_JOINTS]
            msg = JointState(name=names, position=[*map(float, self.q), 0.05, 0.05], velocity=[0.0] * len(names))
            msg.header.stamp = self.get_clock().now().to_msg()
            self.pub.publish(msg)


@contextlib.contextmanager
def still_arm_graph(context, q: np.ndarray, overrides: list[Parameter] | None = None):
    """A :class:`StillRobot` at ``q``, an executor and a planner node spun together; yields
    ``(robot, executor, move client, stop client, the executor's ~/state messages)`` with both services up."""
    robot = StillRobot(context, q)
    node = ArmExecutor(context=context, parameter_overrides=overrides or [])
    planner = Node("planner", context=context)
    states: list[ArmState] = []
    planner.create_subscription(ArmState, "/arm_executor/state", states.append, 50)
    spin = Spinner(context, robot, node, planner)
    try:
        move = planner.create_client(MoveToViewpoint, "/arm_executor/move_to_viewpoint")
        stop = planner.create_client(Trigger, "/arm_executor/stop")
        assert move.wait_for_service(timeout_sec=10) and stop.wait_for_service(timeout_sec=10)
        yield robot, node, move, stop, states
    finally:
        spin.close()
        for n in (planner, node, robot):
            n.destroy_node()


def test_executor_refuses_parameter_changes_it_would_ignore(ros_context):
    node = ArmExecutor(context=ros_context)
    try:
        for name, value in (("service_wait_s", -1.0), ("velocity_scale", math.nan), ("default_viewpoints", ["x"])):
            res = node.set_parameters([Parameter(name, value=value)])[0]
            assert not res.successful and name in res.reason and "start-up" in res.reason, res.reason
        assert node.get_parameter("service_wait_s").value == 5.0
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match="place_step_m must be positive"):
        ArmExecutor(context=ros_context, parameter_overrides=[Parameter("place_step_m", value=0.0)])


@pytest.mark.parametrize(
    ("change", "words"),
    [(lambda p: setattr(p.position, "x", math.nan), "NaN"),
     (lambda p: setattr(p.orientation, "w", 0.0), "zero"),
     (lambda p: setattr(p.orientation, "w", 2.0), "norm is 2")],
)  # fmt: skip
def test_pick_goal_with_a_bad_place_pose_ends_with_a_code_and_a_reason(ros_context, change, words):
    """EXECUTION_FAILED with a message naming the place pose, not ABORTED with code NONE and an empty message (an
    exception escaping the execute callback gives that)."""
    node = ArmExecutor(context=ros_context)
    planner = Node("planner", context=ros_context)
    spin = Spinner(ros_context, node, planner)
    try:
        client = ActionClient(planner, Pick, "/arm_executor/pick")
        assert client.wait_for_server(timeout_sec=10)
        goal = Pick.Goal(viewpoint_names=["left"])
        goal.place_pose.header.frame_id = "base_link"
        goal.place_pose.pose.orientation.w = 1.0
        change(goal.place_pose.pose)
        handle = result_of(client.send_goal_async(goal))
        assert handle.accepted
        res = result_of(handle.get_result_async())
        assert res.status == GoalStatus.STATUS_ABORTED
        assert res.result.error_code == Pick.Result.EXECUTION_FAILED and not res.result.success
        assert "place_pose" in res.result.message and words in res.result.message, res.result.message
    finally:
        spin.close()
        planner.destroy_node()
        node.destroy_node()


def test_a_stop_during_a_motion_leaves_the_arm_idle_and_a_silent_robot_is_named(ros_context):
    """A move to where the camera is succeeds at once; after a stop (or a cancel) the executor's ~/state is IDLE,
    not ERROR; when the joint states stop during a motion, the move fails within seconds saying so, not after the
    motion's timeout."""
    kin = FetchKinematics()
    q_left = kin.solve_ik(load_viewpoints()["left"], frame="lf_camera_optical", q_seed=np.zeros(8)).q
    with still_arm_graph(ros_context, q_left) as (robot, _node, move, stop, states):
        # The viewpoint the arm is at: nothing to move (a zero-length move does not pass the trajectory check).
        res = result_of(move.call_async(MoveToViewpoint.Request(viewpoint_name="left")), 60)
        assert res.success and res.message.startswith("already there"), res.message

        moving = move.call_async(MoveToViewpoint.Request(viewpoint_name="right"))
        wait_for(lambda: any(s.state == ArmState.MOVING for s in states), 60, "the arm moving")
        assert result_of(stop.call_async(Trigger.Request())).success
        res = result_of(moving)
        assert not res.success and res.error_code == MoveToViewpoint.Response.ABORTED, res.message
        n = len(states)
        wait_for(lambda: len(states) > n + 1, 10, "the next states")
        assert states[-1].state == ArmState.IDLE, (states[-1].state, states[-1].last_error)

        moving = move.call_async(MoveToViewpoint.Request(viewpoint_name="right"))
        wait_for(lambda: states[-1].state == ArmState.MOVING, 60, "the arm moving again")
        robot.publishing.clear()
        t0 = time.monotonic()
        res = result_of(moving)
        assert time.monotonic() - t0 < 5.0
        assert not res.success and "no joint states from the robot" in res.message, res.message
        assert states[-1].state == ArmState.ERROR and "joint states" in states[-1].last_error


def test_a_viewpoint_move_may_leave_a_shape_it_starts_in_but_not_enter_one(ros_context):
    """An arm that starts inside an obstacle's shape (the keepout after a place, a glass a failed grasp closed
    around; here a "table" box around the hand) plans its viewpoint move without that shape, so it can leave it;
    the shapes it starts outside of still count (a goal inside the keepout is refused)."""
    kin = FetchKinematics()
    viewpoints = load_viewpoints()
    q_left = kin.solve_ik(viewpoints["left"], frame="lf_camera_optical", q_seed=np.zeros(8)).q
    q_m60 = kin.solve_ik(viewpoints["ring_m60"], frame="lf_camera_optical", q_seed=q_left).q
    hand_left, hand_m60 = (kin.frame_pose(q, "gripper_link")[:3, 3] for q in (q_left, q_m60))
    overrides = [
        Parameter("table_center_xyz", value=hand_left.tolist()), Parameter("table_size_xyz", value=[0.1] * 3),
        Parameter("viewpoint_keepout", value=[*(hand_m60 - 0.05), *(hand_m60 + 0.05)]),
    ]  # fmt: skip
    with still_arm_graph(ros_context, q_left, overrides) as (_robot, node, move, stop, states):
        wait_for(lambda: states, 30, "the executor's state")
        assert [b for _, b in node.kin.collisions(q_left)] == ["obstacle:table"] * 3  # gripper and fingers in it

        res = result_of(move.call_async(MoveToViewpoint.Request(viewpoint_name="ring_m60")), 60)
        assert not res.success and "viewpoint_keepout" in res.message, res.message

        moving = move.call_async(MoveToViewpoint.Request(viewpoint_name="right"))
        wait_for(lambda: moving.done() or states[-1].state == ArmState.MOVING, 60, "a plan out of the table box")
        assert not moving.done(), moving.result().message  # refused: "collision at t = 0.00 s: ...-obstacle:table"
        assert result_of(stop.call_async(Trigger.Request())).success
        assert result_of(moving).error_code == MoveToViewpoint.Response.ABORTED
        assert {"table", "viewpoint_keepout"} <= {o.name for o in node.kin.obstacles}  # the fixed scene is back


def test_builder_checks_parameters_and_request_light_fields_as_a_build_would(ros_context):
    node = DLVBuilder(context=ros_context)
    try:
        for name, value, words in (
            ("tau", -1.0, "tau must be finite"),
            ("pad_px", -3, "pad_px must be >= 1"),
            ("gradient_weight", 2.0, "gradient_weight"),
            ("workspace_max", [-1.0, -1.0, -1.0], "min < max"),
            ("shift_tolerance", math.nan, "shift_tolerance"),
        ):
            res = node.set_parameters([Parameter(name, value=value)])[0]
            assert not res.successful and words in res.reason, (name, res.reason)
        assert node.set_parameters([Parameter("tau", value=0.5)])[0].successful

        from glassloc_msgs.msg import LightField as LightFieldMsg

        for change, words in (
            (lambda m: setattr(m, "world_frame_id", "base_link"), "in frame 'base_link'"),
            (lambda m: setattr(m.camera_pose.orientation, "w", 2.0), "camera_pose: quaternion norm is 2"),
        ):
            msg = LightFieldMsg(capture_id="c0", world_frame_id="world")
            msg.camera_pose.orientation.w = 1.0
            change(msg)
            res = node._on_build(BuildVolume.Request(light_fields=[msg]), BuildVolume.Response())
            assert not res.success and "light field #0 ('c0')" in res.message and words in res.message, res.message
    finally:
        node.destroy_node()


def test_detector_refuses_negative_likelihoods_and_a_non_unit_origin(ros_context, tmp_path):
    from glassloc_ros.grasp import FeatureConfig, GraspClassifier
    from glassloc_ros.nodes.grasp_detector import GraspDetectorNode

    tiny = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)
    model = GraspClassifier(tiny).save(tmp_path / "tiny")
    node = GraspDetectorNode(context=ros_context, parameter_overrides=[Parameter("model_path", value=str(model))])
    try:
        vol = np.random.default_rng(1234).random((8, 8, 8), dtype=np.float32)
        good = volume_to_msg(vol, T_world_grid=np.eye(4), voxel_size_m=0.01, frame_id="world")
        for change, words in (
            (lambda m: setattr(m, "data", (vol - 0.5).ravel().tolist()), "likelihoods must be >= 0"),
            (lambda m: setattr(m.origin.orientation, "w", 3.0), "volume origin: quaternion norm is 3"),
        ):
            msg = volume_to_msg(vol, T_world_grid=np.eye(4), voxel_size_m=0.01, frame_id="world")
            change(msg)
            res = node._on_detect(DetectGrasps.Request(volume=msg), DetectGrasps.Response())
            assert not res.success and words in res.message, res.message
        assert good.origin == matrix_to_pose(np.eye(4))
    finally:
        node.destroy_node()


def test_driver_and_player_refuse_changes_to_parameters_read_at_start_up(ros_context, tmp_path):
    driver = LytroDriver(context=ros_context, parameter_overrides=[Parameter("save_dir", value=str(tmp_path))])
    player = LightFieldPlayer(context=ros_context)
    try:
        for name, value in (("retries", -1), ("io_timeout_s", -1.0), ("port", 70000)):
            res = driver.set_parameters([Parameter(name, value=value)])[0]
            assert not res.successful and f"{name}: read once at start-up" in res.reason, res.reason
        assert not driver.set_parameters([Parameter("encoding", value="bgr8")])[0].successful
        assert driver.set_parameters([Parameter("encoding", value="rgb8")])[0].successful  # read at every capture
        res = player.set_parameters([Parameter("topic", value="elsewhere")])[0]
        assert not res.successful and "start-up" in res.reason
    finally:
        driver.destroy_node()
        player.destroy_node()


def test_builder_clears_unnamed_light_fields_it_built_from(ros_context):
    """A light field without a capture_id is buffered as 'unnamed-<n>'; clear_buffer must remove it too."""
    from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
    from glassloc_ros.lightfield import LightFieldCamera
    from glassloc_ros.nodes.conversions import lightfield_to_msg

    node = DLVBuilder(
        context=ros_context,
        parameter_overrides=[Parameter("workspace_min", value=[-0.05, -0.05, -0.01]),
                             Parameter("workspace_max", value=[0.05, 0.05, 0.05]),
                             Parameter("voxel_size_m", value=0.01), Parameter("num_depths", value=8)],
    )  # fmt: skip
    try:
        cam = LightFieldCamera(width=24, height=24, cx=11.5, cy=11.5, grid=3)
        sc = LambertianScene(SolidTexture.random(np.random.default_rng(7)), planes=[Plane((0, 0, 0), (0, 0, 1))])
        for eye in ([0.02, 0.08, 0.45], [0.02, -0.08, 0.45]):
            lf = render_lambertian(sc, cam, look_at(eye, [0, 0, 0]), capture_id="")[0]
            node._on_light_field(lightfield_to_msg(lf, encoding="32FC3"))
        assert len(node._buffer) == 2 and all(k.startswith("unnamed-") for k in node._buffer)
        res = node._on_build(BuildVolume.Request(clear_buffer=True), BuildVolume.Response())
        assert res.success, res.message
        assert len(node._buffer) == 0
    finally:
        node.destroy_node()
