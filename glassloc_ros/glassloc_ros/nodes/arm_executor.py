"""``arm_executor``: moves the Fetch arm to capture viewpoints and executes grasps; nothing unchecked is sent.

Services ``~/move_to_viewpoint`` (glassloc_msgs/MoveToViewpoint), ``~/execute_grasp`` (ExecuteGrasp) and
``~/stop`` (std_srvs/Trigger); the action ``~/pick`` (glassloc_msgs/Pick); publishes ``~/state`` (ArmState).
Talks to the robot (or the pybullet bridge) with trajectory_msgs/JointTrajectory on ``trajectory_topic`` /
``gripper_topic`` and reads ``/joint_states``. All planning and checking is in :mod:`glassloc_ros.arm`; this node
converts and waits.

Grasps are planned by :func:`glassloc_ros.arm.pick_place.plan_tray_pick`, the code path of the simulator's pick
core: the carried object is attached to the collision model from the lift to the release, release poses are
reachable tray candidates, free moves use the via-point fallbacks. The collision scene is the table and tray
from parameters (a real robot) plus, when ``object_poses_topic`` is set (simulation), every object's
ground-truth bounding shape from the bridge (``sim/object_poses``): the other objects are obstacles and the
grasped one is carried. A new request while the arm moves stops the running one (a jerk-limited stop) first.
All waits use the node clock, so ``use_sim_time:=true`` with the bridge's ``/clock`` works.

The ``pick`` action runs :func:`glassloc_ros.pick.run_pick` (one goal at a time; a goal arriving while a pick runs
or a service request moves the arm is rejected): viewpoint moves in-process (the ``move_to_viewpoint`` code),
capture / DLV build / detection as clients of ``capture_service`` / ``build_volume_service`` / ``detect_service``
(waited on from the action's thread through futures; a missing or silent service fails the stage after
``service_wait_s`` / its timeout), the detector's world-frame grasps converted to base_link (``T_world_base``, or
the bridge's ``base_link`` marker with ``base_pose_source: object_poses``), then :meth:`ArmExecutor.run_grasp`.
A cancel request (or ``~/stop``) sets the pick's cancel event and, during a motion, the robot's stop.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.qos import QoSProfile
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import ArmState, Grasp
from glassloc_msgs.srv import BuildVolume, Capture, DetectGrasps, ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import ARM_JOINTS, FINGER_JOINTS, ArmInputError, FetchKinematics, Obstacle
from glassloc_ros.arm.execution import ExecStatus, execute_plan
from glassloc_ros.arm.grasp_plan import GraspPlan, GraspPlanConfig, GraspPlanner, GraspPlanStatus
from glassloc_ros.arm.kinematics import PlanningCanceledError
from glassloc_ros.arm.pick_place import PickScene, PlaceOrder, TrayModel, plan_tray_pick
from glassloc_ros.arm.trajectory import JointTrajectory, TrajectoryLimits, plan_stop
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_ros.geometry import transform_from_pose_list
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.conversions import checked_pose_to_matrix, matrix_to_pose, pose_to_matrix
from glassloc_ros.pick import Outcome, PickError, PickGoalError, run_pick, validate_goal

# A camera move whose target is this close to the camera's pose is not made (the planner cannot time a move of
# zero length): a request for the viewpoint the arm is at succeeds at once.
ALREADY_THERE_M = 0.002
ALREADY_THERE_RAD = 0.01


def request_pose(pose: Any, what: str) -> np.ndarray:
    """A request's geometry_msgs/Pose as (4, 4), or ArmInputError naming ``what`` and the problem."""
    try:
        return checked_pose_to_matrix(pose, what)
    except ValueError as err:
        raise ArmInputError(str(err)) from err


def refuse_runtime_changes(params: Sequence[Any]) -> SetParametersResult:
    """``add_on_set_parameters_callback`` of a node that reads its parameters only at start-up: a change is
    refused with that reason (rather than accepted and ignored)."""
    names = ", ".join(p.name for p in params)
    return SetParametersResult(
        successful=False, reason=f"{names}: read once at start-up; restart the node with the new value"
    )


def _duration(t: float) -> Duration:
    sec = int(t)
    return Duration(sec=sec, nanosec=round((t - sec) * 1e9))


class ClockStalledError(RuntimeError):
    """The node clock stopped advancing (e.g. ``use_sim_time`` and no ``/clock``): a wait cannot finish."""


class RosRobot:
    """:class:`glassloc_ros.arm.execution.Robot` over topics (blocking waits; call from a worker thread).

    Every wait is measured on the node clock (sim time under ``use_sim_time``); a clock that stops for
    ``clock_stall_s`` of wall time ends the wait as a failure rather than hanging.
    """

    def __init__(self, node: ArmExecutor, *, clock_stall_s: float = 5.0) -> None:
        self.node = node
        self._lock = threading.Lock()
        self._js: dict[str, tuple[float, float]] = {}
        self._stamp = -np.inf
        self.cancel = threading.Event()
        self.clock_stall_s = clock_stall_s
        self.joint_state_timeout_s = 1.0  # the same freshness have_state() asks for
        self.failure = ""  # why the last wait ended early ("" = it did not), for the request's message

    def now(self) -> float:
        """Node-clock time in seconds."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def wait_until(self, done, timeout_s: float, poll_s: float = 0.01) -> bool:
        """Poll ``done()`` until it holds (True) or ``timeout_s`` of node-clock time passed (False).

        Raises ClockStalledError if the node clock does not move for ``clock_stall_s`` of wall time."""
        t0 = last = self.now()
        last_wall = time.monotonic()
        while True:
            if done():
                return True
            t = self.now()
            if t - t0 >= timeout_s:
                return False
            if t != last:
                last, last_wall = t, time.monotonic()
            elif time.monotonic() - last_wall > self.clock_stall_s:
                raise ClockStalledError(f"the node clock stopped at {t:.3f} s (use_sim_time without /clock?)")
            time.sleep(poll_s)

    def sleep(self, duration_s: float) -> None:
        """Sleep ``duration_s`` of node-clock time."""
        self.wait_until(lambda: False, duration_s)

    def on_joint_state(self, msg: JointState) -> None:
        with self._lock:
            vel = msg.velocity if len(msg.velocity) == len(msg.name) else [0.0] * len(msg.name)
            for n, p, v in zip(msg.name, msg.position, vel, strict=False):
                self._js[n] = (float(p), float(v))
            self._stamp = self.now()

    def have_state(self) -> bool:
        with self._lock:
            return all(n in self._js for n in ARM_JOINTS) and self.now() - self._stamp < self.joint_state_timeout_s

    def state_age(self) -> float:
        """Seconds (node clock) since the last joint state."""
        with self._lock:
            return self.now() - self._stamp

    def _state(self, names) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            if not all(n in self._js for n in names):
                raise ArmInputError(f"no joint state for {[n for n in names if n not in self._js]}")
            return np.array([self._js[n][0] for n in names]), np.array([self._js[n][1] for n in names])

    def arm_positions(self) -> np.ndarray:
        return self._state(ARM_JOINTS)[0]

    def send_trajectory(self, traj: JointTrajectory) -> None:
        msg = JointTrajectoryMsg(joint_names=list(traj.joint_names))
        for t, p, v, a in zip(traj.times, traj.positions, traj.velocities, traj.accelerations, strict=True):
            msg.points.append(
                JointTrajectoryPoint(
                    positions=p.tolist(), velocities=v.tolist(), accelerations=a.tolist(), time_from_start=_duration(t)
                )
            )
        self._sent = (self.now(), traj)
        self.node.traj_pub.publish(msg)

    def wait_trajectory(self, timeout_s: float) -> bool:
        t0, traj = self._sent
        goal = traj.positions[-1]
        stopped = []

        self.failure = ""

        def done() -> bool:
            if self.cancel.is_set():
                stopped.append(True)
                return True
            if (age := self.state_age()) > self.joint_state_timeout_s:  # the robot went silent: stop waiting
                self.failure = f"no joint states from the robot for {age:.1f} s (the robot driver stopped?)"
                return True
            q, v = self._state(ARM_JOINTS)
            done_time = self.now() - t0 >= traj.duration
            return bool(done_time and np.max(np.abs(q - goal)) < self.node.goal_tolerance and np.max(np.abs(v)) < 0.02)

        try:
            ok = self.wait_until(done, timeout_s - (self.now() - t0))
        except ClockStalledError as err:  # under use_sim_time a stopped simulator stops /clock too
            self.node.get_logger().error(str(err))
            self.failure = str(err)
            return False
        if stopped:
            self.stop()
            return False
        if self.failure:
            self.node.get_logger().error(f"motion stopped: {self.failure}")
            self.stop()
            return False
        return ok

    def set_gripper(self, width_m: float, force_n: float) -> None:
        f = float(np.clip(width_m / 2, 0.0, 0.05))
        pt = JointTrajectoryPoint(positions=[f, f], effort=[float(force_n)] * 2, time_from_start=_duration(0.0))
        self.node.gripper_pub.publish(JointTrajectoryMsg(joint_names=list(FINGER_JOINTS), points=[pt]))

    def wait_gripper(self, timeout_s: float) -> float:
        """Wait until the fingers have been still for 0.2 s (stalled on an object or at the target)."""
        t0 = self.now()
        still_since: list[float] = []

        def settled() -> bool:
            if self.now() - t0 < min(0.3, timeout_s):
                return False
            _p, v = self._state(FINGER_JOINTS)
            if np.max(np.abs(v)) >= 2e-3:
                still_since.clear()
                return False
            if not still_since:
                still_since.append(self.now())
            return self.now() - still_since[0] > 0.2

        try:
            self.wait_until(settled, timeout_s, poll_s=0.02)
        except ClockStalledError as err:
            self.node.get_logger().error(str(err))
        return float(np.sum(self._state(FINGER_JOINTS)[0]))

    def stop(self) -> None:
        """Jerk-limited stop from the measured state; an empty trajectory (hold) if that cannot be planned or the
        measured state is stale."""
        if self.state_age() > self.joint_state_timeout_s:
            self.node.traj_pub.publish(JointTrajectoryMsg(joint_names=list(ARM_JOINTS)))
            return
        q, v = self._state(ARM_JOINTS)
        res = plan_stop(
            q, np.clip(v, -self.node.limits.velocity, self.node.limits.velocity), np.zeros(8), self.node.limits
        )
        if res.success:
            self.send_trajectory(res.trajectory)
            try:
                self.sleep(res.trajectory.duration)
            except ClockStalledError as err:
                self.node.get_logger().error(str(err))
        else:
            self.node.traj_pub.publish(JointTrajectoryMsg(joint_names=list(ARM_JOINTS)))


def markers_to_objects(msg: MarkerArray, base_frame: str) -> dict[str, Obstacle]:
    """Bounding shapes (base_link) from the bridge's ``sim/object_poses``: per object key (``ns``) the marker
    with id 1 (CYLINDER: scale (2 r, 2 r, h); CUBE: scale = size, pose at the shape's centre). The markers'
    frame is ``base_frame`` or one that the array places base_link in (``ns`` = ``base_frame``, id 0)."""
    T_f_base = np.eye(4)
    frames = {m.header.frame_id for m in msg.markers}
    if frames and frames != {base_frame}:
        base = [m for m in msg.markers if m.ns == base_frame and m.id == 0]
        if len(frames) != 1 or not base:
            raise ArmInputError(f"object markers in {sorted(frames)} without a '{base_frame}' pose marker")
        T_f_base = pose_to_matrix(base[0].pose)
    T_base_f = np.linalg.inv(T_f_base)
    out = {}
    for m in msg.markers:
        if m.id != 1 or m.ns == base_frame or m.action != Marker.ADD:
            continue
        T = T_base_f @ pose_to_matrix(m.pose)
        if m.type == Marker.CYLINDER:
            out[m.ns] = Obstacle(m.ns, "cylinder", (m.scale.x / 2, m.scale.z), T)
        elif m.type == Marker.CUBE:
            out[m.ns] = Obstacle(m.ns, "box", (m.scale.x, m.scale.y, m.scale.z), T)
    return out


class ArmExecutor(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("arm_executor", **kwargs)
        d = self.declare_parameter
        d("trajectory_topic", "arm_controller/joint_trajectory")
        d("gripper_topic", "gripper_controller/command")
        d("joint_state_topic", "/joint_states")
        d("base_frame", "base_link")
        d("velocity_scale", 0.5)
        d("acceleration_limits", [0.3, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5])
        d("jerk_limits", [3.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0])
        d("viewpoints_file", "")
        d("table_center_xyz", [0.72, 0.0, 0.715])
        d("table_size_xyz", [0.8, 1.2, 0.03])
        d("tray_center_xyz", [1.04, 0.0, 0.73])  # centre of the tray's bottom face
        d("tray_size_xyz", [0.25, 0.35, 0.04])  # outer size: x, y, wall height
        d("tray_wall_m", 0.006)
        d("tray_yaw", 0.0)
        d("place_drop_m", 0.01)
        d("place_order", "pack")
        d("object_poses_topic", "")
        d("object_poses_max_age_s", 2.0)
        d("unknown_object_above_m", 0.02)
        d("gripper_force_n", 40.0)
        d("goal_tolerance", 0.02)
        d("timeout_margin_s", 5.0)
        d("state_rate_hz", 2.0)
        # pick action
        d("default_viewpoints", ["left", "right"])
        d("capture_service", "/lytro_driver/capture")
        d("build_volume_service", "/dlv_builder/build_volume")
        d("detect_service", "/grasp_detector/detect_grasps")
        d("service_wait_s", 5.0)
        d("capture_timeout_s", 120.0)
        d("build_timeout_s", 600.0)
        d("detect_timeout_s", 300.0)
        d("world_frame", "world")
        d("base_pose_source", "parameter")
        d("T_world_base", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.base_frame = g("base_frame")
        self.limits = TrajectoryLimits.fetch(
            velocity_scale=float(g("velocity_scale")), acceleration=g("acceleration_limits"), jerk=g("jerk_limits")
        )
        self.goal_tolerance = float(g("goal_tolerance"))
        self.timeout_margin = float(g("timeout_margin_s"))
        self.place_drop = float(g("place_drop_m"))
        self.place_order = PlaceOrder(g("place_order"))
        self.unknown_above = float(g("unknown_object_above_m"))
        self.objects_max_age = float(g("object_poses_max_age_s"))
        self.kin = FetchKinematics()
        T_table = np.eye(4)
        T_table[:3, 3] = g("table_center_xyz")
        table = Obstacle("table", "box", tuple(g("table_size_xyz")), T_table)
        self.table_top_z = float(g("table_center_xyz")[2] + g("table_size_xyz")[2] / 2)
        T_tray = np.eye(4)
        T_tray[:3, :3] = Rotation.from_euler("z", float(g("tray_yaw"))).as_matrix()
        T_tray[:3, 3] = g("tray_center_xyz")
        self.tray = TrayModel(T_tray, tuple(float(v) for v in g("tray_size_xyz")), float(g("tray_wall_m")))
        self.static_obstacles = [table]
        self.kin.set_obstacles([table, *self.tray.boxes()])  # viewpoint moves: the fixed scene
        self.planner = GraspPlanner(self.kin, self.limits, GraspPlanConfig(gripper_force_n=float(g("gripper_force_n"))))
        self.viewpoints = load_viewpoints(g("viewpoints_file") or None)
        self.robot = RosRobot(self)
        self._motion_lock = threading.Lock()
        self._state = ArmState(state=ArmState.IDLE, activity="idle")
        cb = ReentrantCallbackGroup()
        self.traj_pub = self.create_publisher(JointTrajectoryMsg, g("trajectory_topic"), 10)
        self.gripper_pub = self.create_publisher(JointTrajectoryMsg, g("gripper_topic"), 10)
        self.state_pub = self.create_publisher(ArmState, "~/state", 10)
        self.create_subscription(JointState, g("joint_state_topic"), self.robot.on_joint_state, 50, callback_group=cb)
        self.objects_topic = g("object_poses_topic")
        self._objects: tuple[float, MarkerArray] | None = None
        if self.objects_topic:
            self.create_subscription(MarkerArray, self.objects_topic, self._on_objects, 5, callback_group=cb)
        self.create_service(MoveToViewpoint, "~/move_to_viewpoint", self._on_move, callback_group=cb)
        self.create_service(ExecuteGrasp, "~/execute_grasp", self._on_grasp, callback_group=cb)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=cb)
        self.create_timer(1.0 / float(g("state_rate_hz")), self._publish_state, callback_group=cb)
        self._init_pick(cb)
        # Every parameter is read once, above: a change at run time would be accepted and have no effect.
        self.add_on_set_parameters_callback(refuse_runtime_changes)
        src = f"parameters + objects from {self.objects_topic}" if self.objects_topic else "parameters (table, tray)"
        self.get_logger().info(f"arm executor ready; viewpoints: {', '.join(self.viewpoints)}; scene: {src}")

    def _on_objects(self, msg: MarkerArray) -> None:
        self._objects = (self.robot.now(), msg)

    def pick_scene(self) -> PickScene:
        """The collision scene for a grasp: table and tray from parameters, plus the latest object shapes when
        ``object_poses_topic`` is set (waits up to ``object_poses_max_age_s`` for a fresh message; raises
        ClockStalledError / TimeoutError if none comes)."""
        objects: dict[str, Obstacle] = {}
        if self.objects_topic:
            fresh = lambda: self._objects is not None and self.robot.now() - self._objects[0] <= self.objects_max_age  # noqa: E731
            if not self.robot.wait_until(fresh, self.objects_max_age):
                raise TimeoutError(f"no object poses on {self.objects_topic} in the last {self.objects_max_age} s")
            objects = markers_to_objects(self._objects[1], self.base_frame)
        return PickScene(list(self.static_obstacles), self.tray, self.table_top_z, objects)

    # ------------------------------------------------------------------------------------------------ state
    def _set_state(self, state: int, activity: str, error: str | None = None) -> None:
        self._state.state = state
        self._state.activity = activity
        if error is not None:
            self._state.last_error = error
        self._publish_state()

    def _publish_state(self) -> None:
        self._state.header.stamp = self.get_clock().now().to_msg()
        self._state.header.frame_id = self.base_frame
        with contextlib.suppress(ArmInputError):
            self._state.gripper_width_m = float(np.sum(self.robot._state(FINGER_JOINTS)[0]))
        self.state_pub.publish(self._state)

    def _take_arm(self) -> bool:
        """Stop whatever is running and own the arm. False if no joint state arrives."""
        self.robot.cancel.set()
        self._motion_lock.acquire()
        self.robot.cancel.clear()
        deadline = time.monotonic() + 5.0
        while not self.robot.have_state() and time.monotonic() < deadline:
            time.sleep(0.05)
        if not self.robot.have_state():
            self._motion_lock.release()
            return False
        return True

    def _pose_in_base(self, ps: PoseStamped, what: str) -> np.ndarray:
        """``ps`` as a base_link pose; ``ps`` may be in base_link ("" too) or in ``world_frame`` (converted with
        the base pose, :meth:`world_in_base`)."""
        return self._matrix_in_base(ps.header.frame_id, request_pose(ps.pose, what), what)

    def _matrix_in_base(self, frame: str, T: np.ndarray, what: str) -> np.ndarray:
        if frame not in ("", self.base_frame, self.world_frame):
            raise ArmInputError(
                f"{what} must be in {self.base_frame} or {self.world_frame}, got frame '{frame}' (no tf here)"
            )
        if not np.all(np.isfinite(T)):
            raise ArmInputError(f"{what} contains NaN")
        if frame == self.world_frame:
            try:
                T = self.world_in_base() @ T
            except (TimeoutError, ClockStalledError) as err:
                raise ArmInputError(f"{what} is in {self.world_frame}, but the base pose is unknown: {err}") from err
        return T

    # --------------------------------------------------------------------------------------------- services
    def _on_move(self, req: MoveToViewpoint.Request, res: MoveToViewpoint.Response) -> MoveToViewpoint.Response:
        E = MoveToViewpoint.Response  # error-code constants
        try:
            if req.viewpoint_name:
                if req.viewpoint_name not in self.viewpoints:
                    res.success, res.error_code = False, E.UNKNOWN_VIEWPOINT
                    res.message = f"unknown viewpoint '{req.viewpoint_name}'; known: {', '.join(self.viewpoints)}"
                    return res
                T = self.viewpoints[req.viewpoint_name]
            else:
                T = self._pose_in_base(req.camera_pose, "camera_pose")
        except (ArmInputError, ValueError) as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return res
        if not self._take_arm():
            res.success, res.error_code, res.message = False, E.TIMEOUT, "no joint states from the robot"
            return res
        try:
            label = f"moving to viewpoint '{req.viewpoint_name}'" if req.viewpoint_name else "moving to camera pose"
            return self.move_camera(T, label, res)
        finally:
            self._motion_lock.release()

    def move_camera(self, T: np.ndarray, label: str, res: MoveToViewpoint.Response) -> MoveToViewpoint.Response:
        """Plan and execute a camera move to ``T`` ((4, 4) T_base_cam); the caller owns the arm. Fills ``res``."""
        E = MoveToViewpoint.Response  # error-code constants
        self._set_state(ArmState.PLANNING, label)
        T_now = self.kin.camera_pose(self.robot.arm_positions())
        angle = float(Rotation.from_matrix(T_now[:3, :3].T @ T[:3, :3]).magnitude())
        offset = float(np.linalg.norm(T_now[:3, 3] - T[:3, 3]))
        if offset < ALREADY_THERE_M and angle < ALREADY_THERE_RAD:  # a zero-length move does not plan: none needed
            res.success, res.error_code = True, E.NONE
            res.message = f"already there, position error {offset * 1000:.1f} mm"
            res.reached_camera_pose.header.frame_id = self.base_frame
            res.reached_camera_pose.header.stamp = self.get_clock().now().to_msg()
            res.reached_camera_pose.pose = matrix_to_pose(T_now)
            self._set_state(ArmState.IDLE, "idle", "")
            return res
        try:
            scene = self.pick_scene()  # the fixed boxes, plus the objects' shapes in simulation
        except (TimeoutError, ClockStalledError) as err:
            res.success, res.error_code, res.message = False, E.TIMEOUT, str(err)
            self._set_state(ArmState.ERROR, "idle", res.message)
            return res
        fixed = list(self.kin.obstacles)
        self.kin.set_obstacles([*fixed, *scene.objects.values()])
        try:
            stage, _, fail = self.planner.move_to(
                "viewpoint", self.robot.arm_positions(), T, frame="lf_camera_optical", finger=0.05,
                should_stop=self.robot.cancel.is_set,
            )  # fmt: skip
        except ArmInputError as err:
            stage, fail = None, GraspPlan(GraspPlanStatus.UNREACHABLE, reason=str(err))
        except PlanningCanceledError as err:  # a cancel, ~/stop or a newer request: the arm has not moved
            res.success, res.error_code, res.message = False, E.ABORTED, str(err)
            self._set_state(ArmState.IDLE, "idle")
            return res
        finally:
            self.kin.set_obstacles(fixed)
        if fail is not None:
            return self._fail_move(res, fail)
        self._set_state(ArmState.MOVING, label)
        self.robot.failure = ""
        out = execute_plan(GraspPlan(GraspPlanStatus.SUCCESS, [stage]), self.robot, self.limits,
                           cancel=self.robot.cancel, timeout_margin_s=self.timeout_margin)  # fmt: skip
        T_reached = self.kin.camera_pose(self.robot.arm_positions())
        res.reached_camera_pose.header.frame_id = self.base_frame
        res.reached_camera_pose.header.stamp = self.get_clock().now().to_msg()
        res.reached_camera_pose.pose = matrix_to_pose(T_reached)
        res.success = out.success
        codes = {ExecStatus.SUCCESS: E.NONE, ExecStatus.TIMEOUT: E.TIMEOUT, ExecStatus.ABORTED: E.ABORTED}
        res.error_code = codes.get(out.status, E.LIMITS)
        err = float(np.linalg.norm(T_reached[:3, 3] - T[:3, 3]))
        res.message = f"reached, position error {err * 1000:.1f} mm" if out.success else out.reason
        if not out.success and self.robot.failure:
            res.message += f": {self.robot.failure}"
        self._set_state(*self._state_after(out.status, res.message))
        return res

    @staticmethod
    def _state_after(status: ExecStatus, reason: str) -> tuple[int, str, str | None]:
        """``_set_state`` arguments after an execution: IDLE on success, and also after a requested stop (a
        cancel or ``~/stop``: the arm was stopped on purpose and takes requests, ``last_error`` is kept); ERROR
        with the reason otherwise."""
        if status is ExecStatus.SUCCESS:
            return ArmState.IDLE, "idle", ""
        if status is ExecStatus.ABORTED:
            return ArmState.IDLE, "idle", None
        return ArmState.ERROR, "idle", reason

    def _fail_move(self, res, fail: GraspPlan):
        E = type(res)  # MoveToViewpoint.Response or ExecuteGrasp.Response: both carry the codes
        code = {GraspPlanStatus.UNREACHABLE: E.UNREACHABLE, GraspPlanStatus.COLLISION: E.COLLISION}
        res.success, res.error_code, res.message = False, code.get(fail.status, E.LIMITS), fail.reason
        self._set_state(ArmState.ERROR, "idle", fail.reason)
        self.get_logger().warning(fail.reason)
        return res

    def run_grasp(self, T_grasp: np.ndarray, width: float, T_place: np.ndarray | None, res) -> None:
        """Plan and execute a pick-and-place (the ``pick`` action calls this too). Fills ``res``.

        ``T_place`` None: the tray's place candidates (in ``place_order``), else that release pose."""
        E = ExecuteGrasp.Response  # error-code constants
        self._set_state(ArmState.PLANNING, "planning grasp")
        try:
            scene = self.pick_scene()
        except (TimeoutError, ClockStalledError) as err:
            res.success, res.error_code, res.message = False, E.TIMEOUT, str(err)
            self._set_state(ArmState.ERROR, "idle", res.message)
            return
        try:
            pp = plan_tray_pick(
                self.planner, self.robot.arm_positions(), T_grasp, width, scene, place=T_place,
                order=self.place_order, drop_m=self.place_drop, unknown_above_m=self.unknown_above,
                should_stop=self.robot.cancel.is_set,
            )  # fmt: skip
        except PlanningCanceledError as err:  # a cancel, ~/stop or a newer request: the arm has not moved
            res.success, res.error_code, res.message = False, E.ABORTED, str(err)
            self._set_state(ArmState.IDLE, "idle")
            return
        what = f"object '{pp.target_key}'" if pp.target_key else "unknown object"
        self.get_logger().info(f"grasp on {what}: {pp.plan.reason or pp.plan.status.value} ({pp.n_places} places)")
        if not pp.success:
            self._fail_move(res, pp.plan)
            return
        self._set_state(ArmState.GRASPING, "executing grasp")

        def on_stage(stage) -> None:
            if stage.name in ("lift", "release"):
                self._state.holding_object = stage.name == "lift"
            self._set_state(ArmState.GRASPING, stage.name)

        self.robot.failure = ""
        out = execute_plan(
            pp.plan, self.robot, self.limits, cancel=self.robot.cancel, timeout_margin_s=self.timeout_margin,
            on_stage=on_stage,
        )  # fmt: skip
        codes = {ExecStatus.SUCCESS: E.NONE, ExecStatus.TIMEOUT: E.TIMEOUT, ExecStatus.ABORTED: E.ABORTED,
                 ExecStatus.GRIPPER_EMPTY: E.GRIPPER_EMPTY}  # fmt: skip
        res.success, res.error_code = out.success, codes.get(out.status, E.LIMITS)
        res.message = f"placed {what} ({pp.plan.reason})" if out.success else f"{out.stage}: {out.reason}"
        if not out.success and self.robot.failure:
            res.message += f": {self.robot.failure}"
        res.duration_s = out.duration_s
        self._state.holding_object = False
        self._set_state(*self._state_after(out.status, res.message))

    def _on_grasp(self, req: ExecuteGrasp.Request, res: ExecuteGrasp.Response) -> ExecuteGrasp.Response:
        E = ExecuteGrasp.Response  # error-code constants
        try:
            T_grasp = self._matrix_in_base(
                req.grasp_frame.frame_id, request_pose(req.grasp.pose, "grasp pose"), "grasp pose"
            )
            if not (np.isfinite(req.grasp.width_m) and 0 < req.grasp.width_m <= 0.1):
                raise ArmInputError(f"grasp width must be in (0, 0.1] m, got {req.grasp.width_m}")
            T_place = self._pose_in_base(req.place_pose, "place_pose") if req.place_pose.header.frame_id else None
        except (ArmInputError, ValueError) as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return res
        if not self._take_arm():
            res.success, res.error_code, res.message = False, E.TIMEOUT, "no joint states from the robot"
            return res
        try:
            self.run_grasp(T_grasp, float(req.grasp.width_m), T_place, res)
        except ArmInputError as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
        finally:
            self._motion_lock.release()
        self.get_logger().info(f"execute_grasp: {res.message}")
        return res

    def _on_stop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self._pick_stopped = True  # set before the cancel: the pick then does not wait for a cancel request
        self._cancel_pick("stop requested")  # a running pick ends (CANCELED) rather than going on to its next stage
        self.robot.cancel.set()
        with self._motion_lock:  # the running request stops the arm and returns ABORTED
            self.robot.cancel.clear()
        res.success, res.message = True, "stopped"
        return res

    # ----------------------------------------------------------------------------------------- pick action
    def _init_pick(self, cb: ReentrantCallbackGroup) -> None:
        """The ``~/pick`` action: parameters, the three service clients, one goal at a time."""
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.default_viewpoints = [str(n) for n in g("default_viewpoints")]
        self.world_frame = str(g("world_frame"))
        self.base_pose_source = str(g("base_pose_source"))
        if self.base_pose_source not in ("parameter", "object_poses"):
            raise ValueError(f"base_pose_source must be 'parameter' or 'object_poses', got '{self.base_pose_source}'")
        if self.base_pose_source == "object_poses" and not self.objects_topic:
            raise ValueError("base_pose_source 'object_poses' needs object_poses_topic (the bridge's sim/object_poses)")
        self.T_world_base = transform_from_pose_list(list(g("T_world_base")), "T_world_base")
        self.service_wait = float(g("service_wait_s"))
        self.stage_timeouts = {k: float(g(f"{k}_timeout_s")) for k in ("capture", "build", "detect")}
        self.capture_client = self.create_client(Capture, g("capture_service"), callback_group=cb)
        self.build_client = self.create_client(BuildVolume, g("build_volume_service"), callback_group=cb)
        self.detect_client = self.create_client(DetectGrasps, g("detect_service"), callback_group=cb)
        self._pick_lock = threading.Lock()
        self._pick_active = False
        self._pick_cancel: threading.Event | None = None
        self._pick_stopped = False  # the running pick was cancelled by ~/stop, not by an action cancel request
        self._pick_in_motion = False
        self.pick_server = ActionServer(
            self, Pick, "~/pick", execute_callback=self._on_pick, goal_callback=self._on_pick_goal,
            cancel_callback=self._on_pick_cancel, callback_group=cb,
            feedback_pub_qos_profile=QoSProfile(depth=100),  # a burst of fast stages must not drop lines
        )  # fmt: skip

    def _on_pick_goal(self, goal: Pick.Goal) -> GoalResponse:
        """Accept one pick at a time, and none while a service request moves the arm."""
        with self._pick_lock:
            if self._pick_active or self._motion_lock.locked():
                why = "a pick goal is running" if self._pick_active else "the arm is busy with a request"
                self.get_logger().warning(f"pick goal rejected: {why}")
                return GoalResponse.REJECT
            self._pick_active = True  # reserved from here; released when the goal's execution ends
        return GoalResponse.ACCEPT

    def _on_pick_cancel(self, goal_handle: ServerGoalHandle) -> CancelResponse:
        """Cancel the running pick: the sequence stops after (or, for a motion or a service wait, in) the stage."""
        self._cancel_pick("cancel requested")
        return CancelResponse.ACCEPT

    def _cancel_pick(self, why: str) -> None:
        with self._pick_lock:
            if self._pick_cancel is None:
                return
            self._pick_cancel.set()
            if self._pick_in_motion:
                self.robot.cancel.set()  # the running motion stops (jerk-limited) and reports ABORTED
        self.get_logger().info(f"pick: {why}")

    def _on_pick(self, goal_handle: ServerGoalHandle) -> Pick.Result:
        cancel = threading.Event()
        with self._pick_lock:
            self._pick_cancel = cancel
            self._pick_stopped = False
        result = Pick.Result()
        try:
            goal = goal_handle.request
            try:
                names, attempts = validate_goal(
                    list(goal.viewpoint_names), list(self.viewpoints), self.default_viewpoints, int(goal.max_attempts)
                )
                place = goal.place_pose
                T_place = self._pose_in_base(place, "place_pose") if place.header.frame_id else None
            except (PickGoalError, ArmInputError, ValueError) as err:
                code = err.code if isinstance(err, PickGoalError) else PickError.EXECUTION_FAILED
                result.success, result.error_code, result.message = False, int(code), f"invalid goal: {err}"
                self.get_logger().warning(f"pick: {result.message}")
                goal_handle.abort()
                return result

            def feedback(f) -> None:
                goal_handle.publish_feedback(
                    Pick.Feedback(
                        stage=f.stage.value, progress=f.progress, detail=f.detail, perception_s=f.perception_s
                    )
                )
                self.get_logger().info(f"pick [{f.progress:4.0%}] {f.stage.value}: {f.detail}")

            self.get_logger().info(f"pick: viewpoints {names}, up to {attempts} grasp(s)")
            out = run_pick(_PickOps(self, T_place), names, max_attempts=attempts, cancel=cancel, feedback=feedback)
            result.success, result.error_code, result.message = out.success, int(out.error), out.message
            result.attempts, result.refused, result.executed = out.attempts, out.refused, out.executed
            t = out.times
            result.capture_s, result.camera_s, result.volume_s = t.capture_s, t.camera_s, t.volume_s
            result.detect_s, result.perception_s = t.detect_s, t.perception_s
            if out.grasp is not None:
                result.executed_grasp = out.grasp
            if out.error is PickError.CANCELED:  # stopped on purpose: the arm is idle, whatever the stage left
                self._set_state(ArmState.IDLE, "idle")
            if out.error is PickError.CANCELED and self._cancel_request_seen(goal_handle):
                goal_handle.canceled()
            elif out.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
            self.get_logger().info(f"pick: {PickError(out.error).name}: {out.message}")
            return result
        finally:
            with self._pick_lock:
                self._pick_active, self._pick_cancel = False, None

    def _cancel_request_seen(self, goal_handle: ServerGoalHandle, wait_s: float = 2.0) -> bool:
        """Whether the goal is in CANCELING. The cancel callback sets the pick's event *before* rclpy moves the
        goal to CANCELING, so a pick that stops quickly can get here first: wait for the transition then, so the
        goal ends CANCELED (and the cancel response lists it) instead of ABORTED. ``~/stop`` sends no request."""
        deadline = time.monotonic() + wait_s
        while not goal_handle.is_cancel_requested:
            if self._pick_stopped or time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def world_in_base(self) -> np.ndarray:
        """(4, 4) T_base_world from ``T_world_base`` or the bridge's ``base_link`` marker (``base_pose_source``).

        Raises TimeoutError / ClockStalledError (no fresh object poses) or ArmInputError (no base marker)."""
        if self.base_pose_source == "parameter":
            return np.linalg.inv(self.T_world_base)
        fresh = lambda: self._objects is not None and self.robot.now() - self._objects[0] <= self.objects_max_age  # noqa: E731
        if not self.robot.wait_until(fresh, self.objects_max_age):
            raise TimeoutError(f"no object poses on {self.objects_topic} in the last {self.objects_max_age} s")
        for m in self._objects[1].markers:
            if m.ns == self.base_frame and m.id == 0:
                if m.header.frame_id not in ("", self.world_frame):
                    raise ArmInputError(f"the '{self.base_frame}' marker is in '{m.header.frame_id}', not the "
                                        f"world frame '{self.world_frame}'")  # fmt: skip
                return np.linalg.inv(pose_to_matrix(m.pose))
        raise ArmInputError(
            f"{self.objects_topic} carries no '{self.base_frame}' pose marker (ns '{self.base_frame}', id 0)"
        )

    def call_service(
        self, client: Client, request: Any, timeout_s: float, cancel: threading.Event, *, resend: bool = True
    ) -> tuple[Any, str]:
        """Call a service from a callback thread: wait on the future, never spin. (response, "") or (None, why).

        Waits ``service_wait_s`` for the server to appear and ``timeout_s`` for the answer (wall time); returns
        early, abandoning the request, when ``cancel`` is set or every server left. A server that appears while
        the request waits (a restarted node, discovered after the request went to its dead predecessor) never got
        it: the request is sent again once when ``resend`` (idempotent services), else the call fails saying so."""
        name = client.srv_name
        deadline = time.monotonic() + self.service_wait
        while not client.service_is_ready():
            if cancel.is_set():
                return None, "canceled"
            if time.monotonic() > deadline:
                return None, f"service {name} is not available (waited {self.service_wait:g} s)"
            time.sleep(0.05)
        done = threading.Event()
        servers = self.count_services(name)
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        deadline = time.monotonic() + timeout_s
        resent = False
        while not done.wait(0.05):
            if cancel.is_set() or time.monotonic() > deadline:
                client.remove_pending_request(future)
                return None, "canceled" if cancel.is_set() else f"{name} did not answer in {timeout_s:g} s"
            if not client.service_is_ready():  # the server left (its node died): no answer will come
                client.remove_pending_request(future)
                return None, f"service {name} went away before answering (its node stopped or died)"
            now = self.count_services(name)
            if now > servers:  # a server appeared after the request was sent
                if not resend or resent:
                    client.remove_pending_request(future)
                    return None, f"service {name} restarted while the request waited (not sent again)"
                self.get_logger().warning(f"{name}: a new server appeared while the request waited; sending it again")
                client.remove_pending_request(future)
                future = client.call_async(request)
                future.add_done_callback(lambda _f: done.set())
                resent = True
            servers = now
        res = future.result()
        if res is None:
            return None, f"{name} returned no response"
        return res, ""

    def pick_motion(self, cancel: threading.Event, run) -> Outcome | None:
        """Own the arm for one motion of the pick (like a service request) with the pick's cancel wired to it.

        None if no joint states arrive."""
        if not self._take_arm():
            return None
        try:
            with self._pick_lock:
                self._pick_in_motion = True
                if cancel.is_set():
                    self.robot.cancel.set()
            return run()
        finally:
            with self._pick_lock:
                self._pick_in_motion = False
            self._motion_lock.release()


class _PickOps:
    """The pick's stage operations (:class:`glassloc_ros.pick.StageOps`) on this node: moves and grasps
    in-process, capture / volume / detection over the configured services. One instance per goal."""

    REJECTIONS = (ExecuteGrasp.Response.UNREACHABLE, ExecuteGrasp.Response.COLLISION,
                  ExecuteGrasp.Response.INVALID_REQUEST)  # fmt: skip

    def __init__(self, node: ArmExecutor, T_place: np.ndarray | None) -> None:
        self.node = node
        self.T_place = T_place
        self.volume = None

    def move_to_viewpoint(self, name: str, cancel: threading.Event) -> Outcome:
        res = MoveToViewpoint.Response()
        done = self.node.pick_motion(
            cancel, lambda: self.node.move_camera(self.node.viewpoints[name], f"pick: viewpoint '{name}'", res)
        )
        if done is None:
            return Outcome(False, "no joint states from the robot")
        return Outcome(bool(res.success), res.message)

    def capture(self, label: str, cancel: threading.Event) -> Outcome:
        n = self.node
        res, why = n.call_service(  # a capture sent twice could take two pictures
            n.capture_client, Capture.Request(label=label), n.stage_timeouts["capture"], cancel, resend=False
        )
        if res is None:
            return Outcome(False, why)
        timings = {"camera_s": res.camera_s, "download_s": res.download_s, "decode_s": res.decode_s}
        value = res.light_field if res.success else None
        return Outcome(bool(res.success), res.message, value=value, timings=timings if res.success else {})

    def build_volume(self, captures: Sequence[Any], cancel: threading.Event) -> Outcome:
        # This goal's light fields go in the request: the builder's topic buffer (which may hold older captures,
        # or not yet hold these) is neither used nor changed.
        n = self.node
        req = BuildVolume.Request(light_fields=list(captures), clear_buffer=False)
        res, why = n.call_service(n.build_client, req, n.stage_timeouts["build"], cancel)
        if res is None:
            return Outcome(False, why)
        self.volume = res.volume if res.success else None
        msg = f"{res.message} ({res.build_seconds:.1f} s)" if res.success else res.message
        return Outcome(bool(res.success), msg, value=self.volume)

    def detect(self, max_grasps: int, cancel: threading.Event) -> Outcome:
        n = self.node
        req = DetectGrasps.Request(volume=self.volume, max_grasps=int(max_grasps))
        res, why = n.call_service(n.detect_client, req, n.stage_timeouts["detect"], cancel)
        if res is None or not res.success:
            return Outcome(False, why if res is None else res.message)
        frame = res.grasps.header.frame_id
        try:
            if frame in ("", n.base_frame):
                T_base_frame = np.eye(4)
            elif frame == n.world_frame:
                T_base_frame = n.world_in_base()
            else:
                raise ArmInputError(f"grasps in frame '{frame}': only '{n.world_frame}' and '{n.base_frame}' are known")
        except (ArmInputError, TimeoutError, ClockStalledError) as err:
            return Outcome(False, f"cannot convert the grasps to {n.base_frame}: {err}")
        grasps = [
            Grasp(pose=matrix_to_pose(T_base_frame @ pose_to_matrix(g.pose)), width_m=g.width_m, score=g.score)
            for g in res.grasps.grasps
        ]
        return Outcome(True, f"{len(grasps)} grasp(s) in {frame or n.base_frame}: {res.message}", value=grasps)

    def execute(self, grasp: Grasp, cancel: threading.Event) -> Outcome:
        E = ExecuteGrasp.Response
        res = E()
        T = pose_to_matrix(grasp.pose)
        if not np.all(np.isfinite(T)) or not (np.isfinite(grasp.width_m) and 0 < grasp.width_m <= 0.1):
            return Outcome(False, f"INVALID_REQUEST: bad grasp (width {grasp.width_m} m)", rejected=True)

        def run() -> Outcome:
            try:
                self.node.run_grasp(T, float(grasp.width_m), self.T_place, res)
            except ArmInputError as err:
                res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return Outcome(True)

        if self.node.pick_motion(cancel, run) is None:
            return Outcome(False, "no joint states from the robot")
        names = {getattr(E, k): k for k in dir(E) if k.isupper() and isinstance(getattr(E, k), int)}
        msg = res.message if res.success else f"{names.get(res.error_code, res.error_code)}: {res.message}"
        return Outcome(bool(res.success), msg, rejected=not res.success and res.error_code in self.REJECTIONS)


def main(args: list[str] | None = None) -> None:
    run_node(ArmExecutor, args, threads=4)


if __name__ == "__main__":
    main()
