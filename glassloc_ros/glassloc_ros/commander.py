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

Verbs return immediately; ``is_done`` / ``result`` / ``message`` follow progress, ``cancel`` stops the arm
(the executor's ``stop`` service, a jerk-limited stop). It attaches to the caller's node (as pymoveit2 does) and
never spins it from a callback. The ``pick`` action (capture, volume, detection, execution) joins these verbs
when the end-to-end work lands.
"""

from __future__ import annotations

import enum
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from std_srvs.srv import Trigger

from glassloc_msgs.msg import Grasp
from glassloc_msgs.srv import ExecuteGrasp, MoveToViewpoint
from glassloc_ros.nodes.conversions import matrix_to_pose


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
        self._future = None
        self._cancelled = False

    def wait_until_ready(self, timeout_s: float = 30.0) -> bool:
        """Wait for the executor's services (spins nothing)."""
        deadline = time.monotonic() + timeout_s
        for c in (self._move, self._grasp, self._stop):
            if not c.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
                return False
        return True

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
        """Stop the arm now (the running request ends ABORTED)."""
        self._cancelled = True
        self._stop.call_async(Trigger.Request())

    def is_done(self) -> bool:
        return self._future is None or self._future.done()

    def result(self) -> TaskResult:
        if self._future is None or not self._future.done():
            return TaskResult.UNKNOWN
        res = self._future.result()
        if res is None:
            return TaskResult.FAILED
        if res.success:
            return TaskResult.SUCCEEDED
        return TaskResult.CANCELED if self._cancelled else TaskResult.FAILED

    def response(self):
        """The raw service response (error_code, message, ...) once done, else None."""
        return self._future.result() if self._future is not None and self._future.done() else None

    def message(self) -> str:
        r = self.response()
        return "" if r is None else r.message

    def _send(self, client, req) -> None:
        if not self.is_done():
            self.cancel()  # one motion at a time: the executor also stops the running one itself
        self._cancelled = False
        self._future = client.call_async(req)

    def _stamped(self, T: np.ndarray) -> PoseStamped:
        ps = PoseStamped()
        ps.header.frame_id = self.base_frame
        ps.header.stamp = self.node.get_clock().now().to_msg()
        ps.pose = matrix_to_pose(np.asarray(T, dtype=np.float64))
        return ps
