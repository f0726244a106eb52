"""``arm_executor``: moves the Fetch arm to capture viewpoints and executes grasps; nothing unchecked is sent.

Services ``~/move_to_viewpoint`` (glassloc_msgs/MoveToViewpoint), ``~/execute_grasp`` (ExecuteGrasp) and
``~/stop`` (std_srvs/Trigger); the action ``~/pick`` (glassloc_msgs/Pick, :mod:`glassloc_ros.nodes.arm_pick`);
publishes ``~/state`` (ArmState). Talks to the robot (or the pybullet bridge) through
:class:`~glassloc_ros.nodes.arm_robot.RosRobot`: trajectory_msgs/JointTrajectory on ``trajectory_topic`` /
``gripper_topic``, ``/joint_states`` in. All planning and checking is in :mod:`glassloc_ros.arm`; this node
converts (:mod:`glassloc_ros.nodes.arm_conversions`) and waits.

Grasps are planned by :func:`glassloc_ros.arm.pick_place.plan_tray_pick`, the code path of the simulator's pick
core: the carried object is attached to the collision model from the lift to the release, release poses are
reachable tray candidates, free moves use the via-point fallbacks. The collision scene is the table and tray from
parameters (defaults: config/world.yaml's, in base_link) plus, when ``object_poses_topic`` is set, every object's
bounding shape from it (the detector's ``perceived_objects``, or the bridge's ground truth ``sim/object_poses`` for
an oracle): the other objects are obstacles and the grasped one is carried. Viewpoint moves also avoid
``viewpoint_keepout`` (world box). A new request, ``~/stop`` or a pick's cancel stops the running motion (an empty
trajectory: the controller's stop, :meth:`~glassloc_ros.nodes.arm_robot.RosRobot.stop`; ABORTED once the joint
states show the arm still) or ends a planning at its next check. All waits use the node clock
(``use_sim_time:=true`` works). World-frame poses go to base_link with ``T_world_base``, or the bridge's
``base_link`` marker (``base_pose_source: object_poses``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger

from glassloc_msgs.msg import ArmState
from glassloc_msgs.srv import ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import ArmInputError, FetchKinematics, Obstacle
from glassloc_ros.arm.description import FINGER_MAX_M
from glassloc_ros.arm.execution import ExecStatus, execute_plan
from glassloc_ros.arm.grasp_plan import GraspPlan, GraspPlanConfig, GraspPlanner, GraspPlanStatus
from glassloc_ros.arm.kinematics import PlanningCanceledError
from glassloc_ros.arm.pick_place import PickScene, PlaceOrder, fixed_scene, plan_tray_pick
from glassloc_ros.arm.place import PLACE_STEP_M
from glassloc_ros.arm.trajectory import TrajectoryLimits
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_ros.geometry import transform_from_pose_list
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.arm_conversions import box_obstacle, request_pose
from glassloc_ros.nodes.arm_pick import PickAction
from glassloc_ros.nodes.arm_robot import ClockStalledError, ObjectPoses, RosRobot
from glassloc_ros.nodes.conversions import matrix_to_pose
from glassloc_ros.nodes.qos import STREAM_QOS
from glassloc_ros.world import load_world

# A camera move whose target is this close to the camera's pose is not made (the planner cannot time a move of
# zero length): a request for the viewpoint the arm is at succeeds at once.
ALREADY_THERE_M = 0.002
ALREADY_THERE_RAD = 0.01

#: The node's own parameters and their defaults (the pick action's:
#: :data:`~glassloc_ros.nodes.arm_pick.PICK_PARAMETERS`).
PARAMETERS: dict[str, Any] = {
    "trajectory_topic": "arm_controller/joint_trajectory",
    "gripper_topic": "gripper_controller/command",
    "joint_state_topic": "/joint_states",
    "base_frame": "base_link",
    "velocity_scale": 0.5,
    "acceleration_limits": [0.3, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5],
    "jerk_limits": [3.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0],
    "viewpoints_file": "",
    "place_drop_m": 0.01,
    "place_order": "pack",
    "place_step_m": PLACE_STEP_M,
    "object_poses_topic": "",
    "object_poses_max_age_s": 2.0,
    "object_poses_required": True,
    "unknown_object_above_m": 0.02,
    "gripper_force_n": 40.0,
    "goal_tolerance": 0.02,
    "timeout_margin_s": 5.0,
    "state_rate_hz": 2.0,
    "world_frame": "world",
    "base_pose_source": "parameter",
    "T_world_base": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
    "viewpoint_keepout": [0.0] * 6,
}


def refuse_runtime_changes(params: Sequence[Any]) -> SetParametersResult:
    """``add_on_set_parameters_callback`` of a node that reads its parameters only at start-up: a change is
    refused with that reason (rather than accepted and ignored)."""
    names = ", ".join(p.name for p in params)
    return SetParametersResult(successful=False, reason=f"{names}: read once at start-up; restart the node with it")


class ArmExecutor(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("arm_executor", **kwargs)
        scene = load_world().executor_scene()  # the table and tray parameters' defaults, in base_link
        for name, default in {**PARAMETERS, **scene}.items():
            self.declare_parameter(name, default)
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.base_frame = g("base_frame")
        self.world_frame = str(g("world_frame"))
        self.limits = TrajectoryLimits.fetch(
            velocity_scale=float(g("velocity_scale")), acceleration=g("acceleration_limits"), jerk=g("jerk_limits")
        )
        self.timeout_margin = float(g("timeout_margin_s"))
        self.place_drop = float(g("place_drop_m"))
        self.place_order = PlaceOrder(g("place_order"))
        self.place_step = float(g("place_step_m"))
        if not self.place_step > 0:
            raise ValueError(f"place_step_m must be positive, got {self.place_step}")
        self.unknown_above = float(g("unknown_object_above_m"))
        self.kin = FetchKinematics()
        table, self.tray, self.table_top_z = fixed_scene({n: g(n) for n in scene})
        self.static_obstacles, self.placed = [table], []
        self.T_world_base = transform_from_pose_list(list(g("T_world_base")), "T_world_base")
        keepout = box_obstacle("viewpoint_keepout", list(g("viewpoint_keepout")), self.T_world_base)
        self.kin.set_obstacles([table, *self.tray.boxes(), *filter(None, [keepout])])  # viewpoint moves: fixed scene
        self.planner = GraspPlanner(self.kin, self.limits, GraspPlanConfig(gripper_force_n=float(g("gripper_force_n"))))
        self.viewpoints = load_viewpoints(g("viewpoints_file") or None)
        self._state = ArmState(state=ArmState.IDLE, activity="idle")
        cb = ReentrantCallbackGroup()
        self.robot = RosRobot(
            self, self.limits, goal_tolerance=float(g("goal_tolerance")), trajectory_topic=g("trajectory_topic"),
            gripper_topic=g("gripper_topic"), joint_state_topic=g("joint_state_topic"), callback_group=cb,
        )  # fmt: skip
        self.state_pub = self.create_publisher(ArmState, "~/state", STREAM_QOS)
        self.objects_topic = g("object_poses_topic")
        self.objects = None
        if self.objects_topic:
            self.objects = ObjectPoses(
                self.robot, self.objects_topic, max_age_s=float(g("object_poses_max_age_s")),
                required=bool(g("object_poses_required")),
                base_frame=self.base_frame, world_frame=self.world_frame, callback_group=cb,
            )  # fmt: skip
        self.base_pose_source = str(g("base_pose_source"))
        if self.base_pose_source not in ("parameter", "object_poses"):
            raise ValueError(f"base_pose_source must be 'parameter' or 'object_poses', got '{self.base_pose_source}'")
        if self.base_pose_source == "object_poses" and not self.objects_topic:
            raise ValueError("base_pose_source 'object_poses' needs object_poses_topic (the bridge's sim/object_poses)")
        self.create_service(MoveToViewpoint, "~/move_to_viewpoint", self._on_move, callback_group=cb)
        self.create_service(ExecuteGrasp, "~/execute_grasp", self._on_grasp, callback_group=cb)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=cb)
        self.create_timer(1.0 / float(g("state_rate_hz")), self._publish_state, callback_group=cb)
        self.pick = PickAction(self, cb)
        # Every parameter is read once, above: a change at run time would be accepted and have no effect.
        self.add_on_set_parameters_callback(refuse_runtime_changes)
        src = f"parameters + objects from {self.objects_topic}" if self.objects_topic else "parameters (table, tray)"
        self.get_logger().info(f"arm executor ready; viewpoints: {', '.join(self.viewpoints)}; scene: {src}")

    def pick_scene(self) -> PickScene:
        """The collision scene for a grasp: table and tray from parameters, the latest object shapes when
        ``object_poses_topic`` is set (required ones: waits up to ``object_poses_max_age_s``; ClockStalledError /
        TimeoutError if none comes) and, unless they are the ground truth, what this node released in the tray."""
        T_wb = self.T_world_base if self.base_pose_source == "parameter" else None
        objects: dict[str, Obstacle] = self.objects.objects(T_wb) if self.objects is not None else {}
        if self.objects is None or not self.objects.required:
            objects.update({o.name: o for o in self.placed})
        return PickScene(list(self.static_obstacles), self.tray, self.table_top_z, objects)

    def world_in_base(self) -> np.ndarray:
        """(4, 4) T_base_world from ``T_world_base`` or the bridge's ``base_link`` marker (``base_pose_source``).

        Raises TimeoutError / ClockStalledError (no fresh object poses) or ArmInputError (no base marker)."""
        if self.base_pose_source == "parameter":
            return np.linalg.inv(self.T_world_base)
        return np.linalg.inv(self.objects.base_pose())

    def set_state(self, state: int, activity: str, error: str | None = None) -> None:
        self._state.state = state
        self._state.activity = activity
        if error is not None:
            self._state.last_error = error
        self._publish_state()

    def _publish_state(self) -> None:
        self._state.header.stamp = self.get_clock().now().to_msg()
        self._state.header.frame_id = self.base_frame
        with contextlib.suppress(ArmInputError):
            self._state.gripper_width_m = self.robot.gripper_width()
        self.state_pub.publish(self._state)

    def pose_in_base(self, ps: PoseStamped, what: str) -> np.ndarray:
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
                T = self.pose_in_base(req.camera_pose, "camera_pose")
        except (ArmInputError, ValueError) as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return res
        if not self.robot.take_arm():
            res.success, res.error_code, res.message = False, E.TIMEOUT, "no joint states from the robot"
            return res
        try:
            label = f"moving to viewpoint '{req.viewpoint_name}'" if req.viewpoint_name else "moving to camera pose"
            return self.move_camera(T, label, res)
        finally:
            self.robot.motion_lock.release()

    def move_camera(self, T: np.ndarray, label: str, res: MoveToViewpoint.Response) -> MoveToViewpoint.Response:
        """Plan and execute a camera move to ``T`` ((4, 4) T_base_cam); the caller owns the arm. Fills ``res``."""
        E = MoveToViewpoint.Response  # error-code constants
        self.set_state(ArmState.PLANNING, label)
        T_now = self.kin.camera_pose(self.robot.arm_positions())
        angle = float(Rotation.from_matrix(T_now[:3, :3].T @ T[:3, :3]).magnitude())
        offset = float(np.linalg.norm(T_now[:3, 3] - T[:3, 3]))
        if offset < ALREADY_THERE_M and angle < ALREADY_THERE_RAD:  # a zero-length move does not plan: none needed
            res.success, res.error_code = True, E.NONE
            res.message = f"already there, position error {offset * 1000:.1f} mm"
            res.reached_camera_pose.header.frame_id = self.base_frame
            res.reached_camera_pose.header.stamp = self.get_clock().now().to_msg()
            res.reached_camera_pose.pose = matrix_to_pose(T_now)
            self.set_state(ArmState.IDLE, "idle", "")
            return res
        try:
            scene = self.pick_scene()  # the fixed boxes, plus the objects' shapes in simulation
        except (TimeoutError, ClockStalledError) as err:
            res.success, res.error_code, res.message = False, E.TIMEOUT, str(err)
            self.set_state(ArmState.ERROR, "idle", res.message)
            return res
        fixed = list(self.kin.obstacles)
        # Not perceived objects (stale ghosts); an arm inside a shape (keepout, a glass it missed) may leave it.
        obstacles = [*fixed, *(scene.objects.values() if self.objects is None or self.objects.required else [])]
        self.kin.set_obstacles(obstacles)
        inside = {b.removeprefix("obstacle:") for _, b in self.kin.collisions(self.robot.arm_positions())}
        self.kin.set_obstacles([o for o in obstacles if o.name not in inside])
        try:
            stage, _, fail = self.planner.move_to(
                "viewpoint", self.robot.arm_positions(), T, frame="lf_camera_optical", finger=0.05,
                should_stop=self.robot.cancel.is_set,
            )  # fmt: skip
        except ArmInputError as err:
            stage, fail = None, GraspPlan(GraspPlanStatus.UNREACHABLE, reason=str(err))
        except PlanningCanceledError as err:  # a cancel, ~/stop or a newer request: the arm has not moved
            res.success, res.error_code, res.message = False, E.ABORTED, str(err)
            self.set_state(ArmState.IDLE, "idle")
            return res
        finally:
            self.kin.set_obstacles(fixed)
        if fail is not None:
            return self._fail_move(res, fail)
        self.set_state(ArmState.MOVING, label)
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
        self.set_state(*self._state_after(out.status, res.message))
        return res

    @staticmethod
    def _state_after(status: ExecStatus, reason: str) -> tuple[int, str, str | None]:
        """``set_state`` arguments after an execution: IDLE on success, and also after a requested stop (a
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
        self.set_state(ArmState.ERROR, "idle", fail.reason)
        self.get_logger().warning(fail.reason)
        return res

    def run_grasp(self, T_grasp: np.ndarray, width: float, T_place: np.ndarray | None, res) -> None:
        """Plan and execute a pick-and-place (the ``pick`` action calls this too). Fills ``res``.

        ``T_place`` None: the tray's place candidates (in ``place_order``), else that release pose."""
        E = ExecuteGrasp.Response  # error-code constants
        self.set_state(ArmState.PLANNING, "planning grasp")
        try:
            scene = self.pick_scene()
        except (TimeoutError, ClockStalledError) as err:
            res.success, res.error_code, res.message = False, E.TIMEOUT, str(err)
            self.set_state(ArmState.ERROR, "idle", res.message)
            return
        try:
            pp = plan_tray_pick(
                self.planner, self.robot.arm_positions(), T_grasp, width, scene, place=T_place,
                order=self.place_order, drop_m=self.place_drop, place_step_m=self.place_step,
                unknown_above_m=self.unknown_above,
                should_stop=self.robot.cancel.is_set,
            )  # fmt: skip
        except PlanningCanceledError as err:  # a cancel, ~/stop or a newer request: the arm has not moved
            res.success, res.error_code, res.message = False, E.ABORTED, str(err)
            self.set_state(ArmState.IDLE, "idle")
            return
        what = f"object '{pp.target_key}'" if pp.target_key else "unknown object"
        self.get_logger().info(f"grasp on {what}: {pp.plan.reason or pp.plan.status.value} ({pp.n_places} places)")
        if not pp.success:
            self._fail_move(res, pp.plan)
            return
        self.set_state(ArmState.GRASPING, "executing grasp")

        def on_stage(stage) -> None:
            if stage.name in ("lift", "release"):
                self._state.holding_object = stage.name == "lift"
            self.set_state(ArmState.GRASPING, stage.name)

        self.robot.failure = ""
        out = execute_plan(
            pp.plan, self.robot, self.limits, cancel=self.robot.cancel, timeout_margin_s=self.timeout_margin,
            on_stage=on_stage,
        )  # fmt: skip
        codes = {ExecStatus.SUCCESS: E.NONE, ExecStatus.TIMEOUT: E.TIMEOUT, ExecStatus.ABORTED: E.ABORTED,
                 ExecStatus.GRIPPER_EMPTY: E.GRIPPER_EMPTY}  # fmt: skip
        res.success, res.error_code = out.success, codes.get(out.status, E.LIMITS)
        self.placed += pp.released(self.kin, T_grasp, f"placed_{len(self.placed)}") if out.success else []
        res.message = f"placed {what} ({pp.plan.reason})" if out.success else f"{out.stage}: {out.reason}"
        if not out.success and self.robot.failure:
            res.message += f": {self.robot.failure}"
        res.duration_s = out.duration_s
        self._state.holding_object = False
        self.set_state(*self._state_after(out.status, res.message))

    def _on_grasp(self, req: ExecuteGrasp.Request, res: ExecuteGrasp.Response) -> ExecuteGrasp.Response:
        E = ExecuteGrasp.Response  # error-code constants
        try:
            pose = request_pose(req.grasp.pose, "grasp pose")
            T_grasp = self._matrix_in_base(req.grasp_frame.frame_id, pose, "grasp pose")
            if not (np.isfinite(req.grasp.width_m) and 0 < req.grasp.width_m <= 2 * FINGER_MAX_M):
                raise ArmInputError(f"grasp width must be in (0, {2 * FINGER_MAX_M}] m, got {req.grasp.width_m}")
            T_place = self.pose_in_base(req.place_pose, "place_pose") if req.place_pose.header.frame_id else None
        except (ArmInputError, ValueError) as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return res
        if not self.robot.take_arm():
            res.success, res.error_code, res.message = False, E.TIMEOUT, "no joint states from the robot"
            return res
        try:
            self.run_grasp(T_grasp, float(req.grasp.width_m), T_place, res)
        except ArmInputError as err:
            res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
        finally:
            self.robot.motion_lock.release()
        self.get_logger().info(f"execute_grasp: {res.message}")
        return res

    def _on_stop(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.pick.stop()  # a running pick ends (CANCELED) rather than going on to its next stage
        self.robot.cancel.set()
        with self.robot.motion_lock:  # the running request stops the arm (or its planning) and returns ABORTED
            self.robot.cancel.clear()
        res.success, res.message = True, "stopped"
        return res


def main(args: list[str] | None = None) -> None:
    run_node(ArmExecutor, args, threads=4)


if __name__ == "__main__":
    main()
