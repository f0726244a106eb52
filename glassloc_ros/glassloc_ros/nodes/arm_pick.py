"""The arm executor's ``~/pick`` action (glassloc_msgs/Pick): :func:`glassloc_ros.pick.run_pick` on the node.

:class:`PickAction` owns the action server, its parameters and the three service clients; one goal at a time (a
goal arriving while a pick runs or a service request moves the arm is rejected). :class:`PickOps` are the stage
operations: viewpoint moves and grasps in-process (the node's ``move_camera`` / ``run_grasp``), capture / DLV build
/ detection as clients of ``capture_service`` / ``build_volume_service`` / ``detect_service``, waited on from the
action's thread through futures (a missing or silent service fails the stage after ``service_wait_s`` / its
timeout). A cancel request (or the node's ``~/stop``) sets the pick's cancel event and, during a motion or a grasp's
planning, the robot's cancel.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import CallbackGroup
from rclpy.client import Client
from rclpy.node import Node

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import ArmState, Grasp
from glassloc_msgs.srv import BuildVolume, Capture, DetectGrasps, ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import ArmInputError
from glassloc_ros.arm.description import FINGER_MAX_M
from glassloc_ros.nodes.arm_robot import ClockStalledError
from glassloc_ros.nodes.conversions import matrix_to_pose, pose_to_matrix
from glassloc_ros.nodes.qos import FEEDBACK_QOS
from glassloc_ros.pick import Outcome, PickError, PickGoalError, run_pick, validate_goal

#: The action's parameters (declared on the executor node) and their defaults.
PICK_PARAMETERS: dict[str, Any] = {
    "default_viewpoints": ["left", "right"],
    "capture_service": "/lytro_driver/capture",
    "build_volume_service": "/dlv_builder/build_volume",
    "detect_service": "/grasp_detector/detect_grasps",
    "service_wait_s": 5.0,
    "capture_timeout_s": 120.0,
    "build_timeout_s": 600.0,
    "detect_timeout_s": 300.0,
}


class PickAction:
    """The ``~/pick`` action server of an :class:`~glassloc_ros.nodes.arm_executor.ArmExecutor`.

    ``node`` is that executor: the action uses its ``robot`` (a :class:`~glassloc_ros.nodes.arm_robot.RosRobot`),
    ``viewpoints``, ``base_frame``, ``world_frame``, ``move_camera``, ``run_grasp``, ``set_state``, ``pose_in_base``
    and ``world_in_base`` (not imported here, so the node module alone depends on this one).
    """

    def __init__(self, node: Node, cb: CallbackGroup) -> None:
        self.node = node
        for name, default in PICK_PARAMETERS.items():
            node.declare_parameter(name, default)
        g = lambda n: node.get_parameter(n).value  # noqa: E731
        self.default_viewpoints = [str(n) for n in g("default_viewpoints")]
        self.service_wait = float(g("service_wait_s"))
        self.stage_timeouts = {k: float(g(f"{k}_timeout_s")) for k in ("capture", "build", "detect")}
        self.capture_client = node.create_client(Capture, g("capture_service"), callback_group=cb)
        self.build_client = node.create_client(BuildVolume, g("build_volume_service"), callback_group=cb)
        self.detect_client = node.create_client(DetectGrasps, g("detect_service"), callback_group=cb)
        self._lock = threading.Lock()
        self._active = False
        self._cancel: threading.Event | None = None
        self._stopped = False  # the running pick was cancelled by ~/stop, not by an action cancel request
        self._in_motion = False
        self.server = ActionServer(
            node, Pick, "~/pick", execute_callback=self._on_pick, goal_callback=self._on_goal,
            cancel_callback=self._on_cancel, callback_group=cb, feedback_pub_qos_profile=FEEDBACK_QOS,
        )  # fmt: skip

    def _on_goal(self, goal: Pick.Goal) -> GoalResponse:
        """Accept one pick at a time, and none while a service request moves the arm."""
        with self._lock:
            if self._active or self.node.robot.motion_lock.locked():
                why = "a pick goal is running" if self._active else "the arm is busy with a request"
                self.node.get_logger().warning(f"pick goal rejected: {why}")
                return GoalResponse.REJECT
            self._active = True  # reserved from here; released when the goal's execution ends
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle: ServerGoalHandle) -> CancelResponse:
        """Cancel the running pick: the sequence stops after (or, for a motion, a planning or a service wait, in)
        the stage."""
        self.cancel("cancel requested")
        return CancelResponse.ACCEPT

    def stop(self) -> None:
        """``~/stop``: the running pick ends CANCELED without waiting for a cancel request."""
        self._stopped = True  # set before the cancel: the pick then does not wait for a cancel request
        self.cancel("stop requested")

    def cancel(self, why: str) -> None:
        with self._lock:
            if self._cancel is None:
                return
            self._cancel.set()
            if self._in_motion:
                self.node.robot.cancel.set()  # the running motion (or planning) stops and reports ABORTED
        self.node.get_logger().info(f"pick: {why}")

    def _on_pick(self, goal_handle: ServerGoalHandle) -> Pick.Result:
        node, log = self.node, self.node.get_logger()
        cancel = threading.Event()
        with self._lock:
            self._cancel = cancel
            self._stopped = False
        result = Pick.Result()
        try:
            goal = goal_handle.request
            try:
                names, attempts = validate_goal(
                    list(goal.viewpoint_names), list(node.viewpoints), self.default_viewpoints, int(goal.max_attempts)
                )
                place = goal.place_pose
                T_place = node.pose_in_base(place, "place_pose") if place.header.frame_id else None
            except (PickGoalError, ArmInputError, ValueError) as err:
                code = err.code if isinstance(err, PickGoalError) else PickError.EXECUTION_FAILED
                result.success, result.error_code, result.message = False, int(code), f"invalid goal: {err}"
                log.warning(f"pick: {result.message}")
                goal_handle.abort()
                return result

            def feedback(f) -> None:
                goal_handle.publish_feedback(
                    Pick.Feedback(
                        stage=f.stage.value, progress=f.progress, detail=f.detail, perception_s=f.perception_s
                    )
                )
                log.info(f"pick [{f.progress:4.0%}] {f.stage.value}: {f.detail}")

            log.info(f"pick: viewpoints {names}, up to {attempts} grasp(s)")
            out = run_pick(PickOps(self, T_place), names, max_attempts=attempts, cancel=cancel, feedback=feedback)
            result.success, result.error_code, result.message = out.success, int(out.error), out.message
            result.attempts, result.refused, result.executed = out.attempts, out.refused, out.executed
            t = out.times
            result.capture_s, result.camera_s, result.volume_s = t.capture_s, t.camera_s, t.volume_s
            result.detect_s, result.perception_s = t.detect_s, t.perception_s
            if out.grasp is not None:
                result.executed_grasp = out.grasp
            if out.error is PickError.CANCELED:  # stopped on purpose: the arm is idle, whatever the stage left
                node.set_state(ArmState.IDLE, "idle")
            if out.error is PickError.CANCELED and self._cancel_request_seen(goal_handle):
                goal_handle.canceled()
            elif out.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
            log.info(f"pick: {PickError(out.error).name}: {out.message}")
            return result
        finally:
            with self._lock:
                self._active, self._cancel = False, None

    def _cancel_request_seen(self, goal_handle: ServerGoalHandle, wait_s: float = 2.0) -> bool:
        """Whether the goal is in CANCELING. The cancel callback sets the pick's event *before* rclpy moves the
        goal to CANCELING, so a pick that stops quickly can get here first: wait for the transition then, so the
        goal ends CANCELED (and the cancel response lists it) instead of ABORTED. ``~/stop`` sends no request."""
        deadline = time.monotonic() + wait_s
        while not goal_handle.is_cancel_requested:
            if self._stopped or time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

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
        servers = self.node.count_services(name)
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
            now = self.node.count_services(name)
            if now > servers:  # a server appeared after the request was sent
                if not resend or resent:
                    client.remove_pending_request(future)
                    return None, f"service {name} restarted while the request waited (not sent again)"
                self.node.get_logger().warning(
                    f"{name}: a new server appeared while the request waited; sending it again"
                )
                client.remove_pending_request(future)
                future = client.call_async(request)
                future.add_done_callback(lambda _f: done.set())
                resent = True
            servers = now
        res = future.result()
        if res is None:
            return None, f"{name} returned no response"
        return res, ""

    def motion(self, cancel: threading.Event, run) -> Outcome | None:
        """Own the arm for one motion of the pick (like a service request) with the pick's cancel wired to it.

        None if no joint states arrive."""
        robot = self.node.robot
        if not robot.take_arm():
            return None
        try:
            with self._lock:
                self._in_motion = True
                if cancel.is_set():
                    robot.cancel.set()
            return run()
        finally:
            with self._lock:
                self._in_motion = False
            robot.motion_lock.release()


def refused_before_moving(res: ExecuteGrasp.Response) -> bool:
    """Whether a failed ``execute_grasp`` answer left the arm where it was, so the pick may try its next grasp:
    refused as unreachable, in collision or invalid, or over a limit in planning (LIMITS with ``duration_s`` 0:
    a plan whose straight line deviates too far, for one; LIMITS after a motion started carries its time)."""
    E = ExecuteGrasp.Response
    if res.success:
        return False
    return res.error_code in (E.UNREACHABLE, E.COLLISION, E.INVALID_REQUEST) or (
        res.error_code == E.LIMITS and res.duration_s <= 0.0
    )


class PickOps:
    """The pick's stage operations (:class:`glassloc_ros.pick.StageOps`) of one goal on a :class:`PickAction`."""

    def __init__(self, action: PickAction, T_place: np.ndarray | None) -> None:
        self.action = action
        self.node = action.node
        self.T_place = T_place
        self.volume = None

    def move_to_viewpoint(self, name: str, cancel: threading.Event) -> Outcome:
        res = MoveToViewpoint.Response()
        done = self.action.motion(
            cancel, lambda: self.node.move_camera(self.node.viewpoints[name], f"pick: viewpoint '{name}'", res)
        )
        if done is None:
            return Outcome(False, "no joint states from the robot")
        return Outcome(bool(res.success), res.message)

    def capture(self, label: str, cancel: threading.Event) -> Outcome:
        a = self.action
        res, why = a.call_service(  # a capture sent twice could take two pictures
            a.capture_client, Capture.Request(label=label), a.stage_timeouts["capture"], cancel, resend=False
        )
        if res is None:
            return Outcome(False, why)
        timings = {"camera_s": res.camera_s, "download_s": res.download_s, "decode_s": res.decode_s}
        value = res.light_field if res.success else None
        return Outcome(bool(res.success), res.message, value=value, timings=timings if res.success else {})

    def build_volume(self, captures: Sequence[Any], cancel: threading.Event) -> Outcome:
        # This goal's light fields go in the request: the builder's topic buffer (which may hold older captures,
        # or not yet hold these) is neither used nor changed.
        a = self.action
        req = BuildVolume.Request(light_fields=list(captures), clear_buffer=False)
        res, why = a.call_service(a.build_client, req, a.stage_timeouts["build"], cancel)
        if res is None:
            return Outcome(False, why)
        self.volume = res.volume if res.success else None
        msg = f"{res.message} ({res.build_seconds:.1f} s)" if res.success else res.message
        return Outcome(bool(res.success), msg, value=self.volume)

    def detect(self, max_grasps: int, cancel: threading.Event) -> Outcome:
        a, n = self.action, self.node
        req = DetectGrasps.Request(volume=self.volume, max_grasps=int(max_grasps))
        asked = n.robot.now()
        res, why = a.call_service(a.detect_client, req, a.stage_timeouts["detect"], cancel)
        if res is None or not res.success:
            return Outcome(False, why if res is None else res.message)
        if n.objects is not None:  # the detector publishes what it perceived before it answers: plan against that
            n.objects.received_since(asked, 2.0)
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
        if not np.all(np.isfinite(T)) or not (np.isfinite(grasp.width_m) and 0 < grasp.width_m <= 2 * FINGER_MAX_M):
            return Outcome(False, f"INVALID_REQUEST: bad grasp (width {grasp.width_m} m)", rejected=True)

        def run() -> Outcome:
            try:
                self.node.run_grasp(T, float(grasp.width_m), self.T_place, res)
            except ArmInputError as err:
                res.success, res.error_code, res.message = False, E.INVALID_REQUEST, str(err)
            return Outcome(True)

        if self.action.motion(cancel, run) is None:
            return Outcome(False, "no joint states from the robot")
        names = {getattr(E, k): k for k in dir(E) if k.isupper() and isinstance(getattr(E, k), int)}
        msg = res.message if res.success else f"{names.get(res.error_code, res.error_code)}: {res.message}"
        return Outcome(bool(res.success), msg, rejected=refused_before_moving(res))
