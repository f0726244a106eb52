"""A small client API for task planners, in the spirit of nav2_simple_commander.

    import rclpy
    from glassloc_ros.commander import GlassLocCommander

    rclpy.init()
    node = rclpy.create_node("task_planner")
    arm = GlassLocCommander(node)
    arm.wait_until_ready()
    arm.move_to_viewpoint("left")
    while not arm.is_done():
        rclpy.spin_once(node, timeout_sec=0.1)
    print(arm.result())            # TaskResult.SUCCEEDED / FAILED + arm.message()

    arm.pick(["left", "right"], max_attempts=3, feedback_callback=print)   # the executor's ~/pick action
    while not arm.is_done():
        rclpy.spin_once(node, timeout_sec=0.1)
    print(arm.result(), arm.response().error_code, arm.message())

Verbs return immediately; ``is_done`` / ``result`` / ``message`` / ``response`` follow the latest verb;
``cancel`` cancels a running pick goal, or else stops the arm (the executor's ``stop`` service, a jerk-limited
stop). It attaches to the caller's node (as pymoveit2 does) and never spins it from a callback.

From a shell (``. scripts/activate`` first): ``glassloc_commander pick --viewpoints left right --attempts 3``
(``ros2 run glassloc_ros glassloc_commander ...`` on a ROS install; ``python -m glassloc_ros.commander`` works
too) prints every feedback line and the result; Ctrl-C cancels the goal. Exit code 0 when the pick succeeded,
1 when it failed or was rejected, 2 when the executor was not found, 130 when cancelled.
"""

from __future__ import annotations

import argparse
import enum
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionClient
from rclpy.node import Node
from std_srvs.srv import Trigger

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import Grasp
from glassloc_msgs.srv import ExecuteGrasp, MoveToViewpoint
from glassloc_ros.nodes.conversions import matrix_to_pose
from glassloc_ros.nodes.qos import FEEDBACK_QOS
from glassloc_ros.pick import PickError


class TaskResult(enum.Enum):
    UNKNOWN = 0
    SUCCEEDED = 1
    FAILED = 2
    CANCELED = 3


class GlassLocCommander:
    """Client of the arm executor's services (``executor`` = its node name)."""

    def __init__(self, node: Node, *, executor: str = "arm_executor", base_frame: str = "base_link") -> None:
        self.node = node
        self.base_frame = base_frame
        self._move = node.create_client(MoveToViewpoint, f"/{executor}/move_to_viewpoint")
        self._grasp = node.create_client(ExecuteGrasp, f"/{executor}/execute_grasp")
        self._stop = node.create_client(Trigger, f"/{executor}/stop")
        self._pick = ActionClient(node, Pick, f"/{executor}/pick", feedback_sub_qos_profile=FEEDBACK_QOS)
        self._future = None
        self._cancelled = False
        self._goal_future = None  # pick: goal acceptance, then the result
        self._goal_handle = None
        self._result_future = None
        self._last_feedback: Pick.Feedback | None = None

    def wait_until_ready(self, timeout_s: float = 30.0) -> bool:
        """Wait for the executor's services (spins nothing)."""
        deadline = time.monotonic() + timeout_s
        for c in (self._move, self._grasp, self._stop):
            if not c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                return False
        return self._pick.wait_for_server(timeout_sec=max(0.0, deadline - time.monotonic()))

    def pick(
        self,
        viewpoints: Sequence[str] = (),
        *,
        place: np.ndarray | None = None,
        max_attempts: int = 1,
        feedback_callback: Callable[[Pick.Feedback], None] | None = None,
    ) -> None:
        """Send a ``pick`` goal: capture at ``viewpoints`` (empty = the executor's default), build the volume,
        detect, try up to ``max_attempts`` ranked grasps; ``place`` ((4, 4) base_link) or the tray.

        ``feedback_callback`` gets every Pick.Feedback (from the caller's spin)."""
        if not self.is_done():
            self.cancel()
        goal = Pick.Goal(viewpoint_names=[str(v) for v in viewpoints], max_attempts=int(max_attempts))
        if place is not None:
            goal.place_pose = self._stamped(place)

        def on_feedback(msg) -> None:
            self._last_feedback = msg.feedback
            if feedback_callback is not None:
                feedback_callback(msg.feedback)

        self._future, self._cancelled, self._goal_handle, self._result_future = None, False, None, None
        self._last_feedback = None
        self._goal_future = self._pick.send_goal_async(goal, feedback_callback=on_feedback)

    def _goal_answered(self) -> bool:
        """True once the executor accepted or rejected the goal; asks for the result once it is accepted.

        (Polled rather than a done-callback: a future reads done before its callbacks have run.)"""
        if self._goal_future is None or not self._goal_future.done():
            return False
        if self._goal_handle is None:
            self._goal_handle = self._goal_future.result()
            if self._goal_handle is not None and self._goal_handle.accepted:
                self._result_future = self._goal_handle.get_result_async()
        return True

    def feedback(self) -> Pick.Feedback | None:
        """The latest pick feedback (stage, progress, detail), or None. Feedback is a topic and the result a
        service: the last line may arrive just after ``is_done()``."""
        return self._last_feedback

    def move_to_viewpoint(self, name: str = "", *, camera_pose: np.ndarray | None = None) -> None:
        """Move the camera to a named viewpoint or to ``camera_pose`` ((4, 4) T_base_cam)."""
        req = MoveToViewpoint.Request(viewpoint_name=name)
        if not name:
            if camera_pose is None:
                raise ValueError("give a viewpoint name or a camera pose")
            req.camera_pose = self._stamped(camera_pose)
        self._send(self._move, req)

    def execute_grasp(self, T_base_grasp: np.ndarray, width_m: float, *, place: np.ndarray | None = None) -> None:
        """Pick with a GlassLoc grasp pose ((4, 4), base_link) and put it on the tray (or at ``place``)."""
        req = ExecuteGrasp.Request(grasp=Grasp(pose=matrix_to_pose(np.asarray(T_base_grasp)), width_m=float(width_m)))
        req.grasp_frame.frame_id = self.base_frame
        if place is not None:
            req.place_pose = self._stamped(place)
        self._send(self._grasp, req)

    def cancel(self) -> None:
        """Cancel the running pick goal (it ends CANCELED); otherwise stop the arm now (the running request
        ends ABORTED)."""
        self._cancelled = True
        if self._goal_future is not None and not self.is_done():
            if self._goal_answered():
                self._goal_handle.cancel_goal_async()
            else:  # not yet accepted: cancel as soon as it is
                self._goal_future.add_done_callback(
                    lambda f: f.result() is not None and f.result().accepted and f.result().cancel_goal_async()
                )
            return
        self._stop.call_async(Trigger.Request())

    def is_done(self) -> bool:
        if self._goal_future is not None:
            if not self._goal_answered():
                return False
            return self._result_future is None or self._result_future.done()
        return self._future is None or self._future.done()

    def result(self) -> TaskResult:
        if not self.is_done() or (self._future is None and self._goal_future is None):
            return TaskResult.UNKNOWN
        if self._goal_future is not None:
            if self._result_future is None:  # rejected (or no answer)
                return TaskResult.FAILED
            wrapped = self._result_future.result()
            if wrapped is None:
                return TaskResult.FAILED
            if wrapped.status == GoalStatus.STATUS_SUCCEEDED:
                return TaskResult.SUCCEEDED
            if wrapped.status == GoalStatus.STATUS_CANCELED or wrapped.result.error_code == Pick.Result.CANCELED:
                return TaskResult.CANCELED
            return TaskResult.FAILED
        res = self._future.result()
        if res is None:
            return TaskResult.FAILED
        if res.success:
            return TaskResult.SUCCEEDED
        return TaskResult.CANCELED if self._cancelled else TaskResult.FAILED

    def response(self) -> Any:
        """Once done: the raw service response, or the pick's Pick.Result (error_code, message, attempts,
        executed_grasp); else None (also for a rejected goal)."""
        if not self.is_done():
            return None
        if self._goal_future is not None:
            wrapped = self._result_future.result() if self._result_future is not None else None
            return None if wrapped is None else wrapped.result
        return self._future.result() if self._future is not None else None

    def message(self) -> str:
        if self._goal_future is not None and self.is_done() and self._result_future is None:
            if self._goal_handle is None:
                return "no answer to the pick goal"
            return "pick goal rejected (the executor runs another pick or the arm is busy)"
        r = self.response()
        return "" if r is None else r.message

    def _send(self, client, req) -> None:
        if not self.is_done():
            self.cancel()  # one motion at a time: the executor also stops the running one itself
        self._cancelled = False
        self._goal_future = self._goal_handle = self._result_future = None
        self._future = client.call_async(req)

    def _stamped(self, T: np.ndarray) -> PoseStamped:
        ps = PoseStamped()
        ps.header.frame_id = self.base_frame
        ps.header.stamp = self.node.get_clock().now().to_msg()
        ps.pose = matrix_to_pose(np.asarray(T, dtype=np.float64))
        return ps


def _error_name(code: int) -> str:
    try:
        return PickError(code).name
    except ValueError:
        return str(code)


def main(argv: list[str] | None = None) -> int:
    """``python -m glassloc_ros.commander pick ...``: send one pick goal, print feedback and the result."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    p = argparse.ArgumentParser(prog="glassloc_commander", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="verb", required=True)
    pk = sub.add_parser("pick", help="capture, build the DLV, detect and execute (the executor's ~/pick action)")
    pk.add_argument("--viewpoints", nargs="*", default=[], help="viewpoint names in order (default: executor's)")
    pk.add_argument("--attempts", type=int, default=1, help="ranked grasps to try while planning rejects them")
    pk.add_argument("--executor", default="arm_executor", help="the executor's node name")
    pk.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the executor")
    args = p.parse_args(argv)
    # rclpy's own SIGINT handler shuts the context down; without it Ctrl-C is a KeyboardInterrupt and the node
    # can still send the cancel request and wait for the CANCELED result.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("glassloc_commander")
    arm = GlassLocCommander(node, executor=args.executor)
    code = 1
    try:
        if not arm.wait_until_ready(args.wait):
            print(f"no executor '/{args.executor}' found in {args.wait:g} s", file=sys.stderr)
            return 2

        def show(fb: Pick.Feedback) -> None:
            print(f"[{fb.progress:4.0%}] {fb.stage}: {fb.detail}", flush=True)

        # Ctrl-C only sets a flag: an exception raised inside rclpy's handling of the goal response could lose it.
        interrupted = threading.Event()
        signal.signal(signal.SIGINT, lambda *_: interrupted.set())
        arm.pick(args.viewpoints, max_attempts=args.attempts, feedback_callback=show)
        deadline = None
        while not arm.is_done():
            if interrupted.is_set() and deadline is None:
                print("Ctrl-C: cancelling the pick goal ...", flush=True)
                interrupted.clear()
                arm.cancel()
                deadline = time.monotonic() + 30.0
            elif deadline is not None and (interrupted.is_set() or time.monotonic() > deadline):
                break  # a second Ctrl-C, or no answer to the cancel
            rclpy.spin_once(node, timeout_sec=0.1)
        # The last feedback line (a topic) may come just after the result (a service): give it a moment.
        deadline = time.monotonic() + 2.0
        while (fb := arm.feedback()) is not None and fb.detail.endswith(": started") and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        outcome = arm.result()
        res = arm.response()
        detail = f"{_error_name(res.error_code)} after {res.attempts} attempt(s)" if res is not None else "no result"
        print(f"result: {outcome.name} ({detail}): {arm.message()}", flush=True)
        code = {TaskResult.SUCCEEDED: 0, TaskResult.CANCELED: 130}.get(outcome, 1)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
