"""The arm executor's robot interface: joint states in, trajectories and gripper commands out, the bridge's object
poses; who owns the arm.

:class:`RosRobot` is the :class:`glassloc_ros.arm.execution.Robot` the core executes plans on, over topics
(blocking waits: call it from a worker thread). :class:`ObjectPoses` holds the latest ``sim/object_poses`` of the
simulation bridge (object shapes, the base pose). Every wait is measured on the node clock (sim time under
``use_sim_time``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from visualization_msgs.msg import MarkerArray

from glassloc_ros.arm import ARM_JOINTS, FINGER_JOINTS, ArmInputError, Obstacle
from glassloc_ros.arm.trajectory import JointTrajectory, TrajectoryLimits
from glassloc_ros.nodes.arm_conversions import (
    base_pose_from_markers,
    gripper_command_msg,
    markers_to_objects,
    trajectory_to_msg,
)

#: Seconds (node clock) without joint states after which the robot counts as silent: a motion wait ends, a stop
#: waits no longer for the arm to come to rest, and a request waits no longer for a state.
JOINT_STATE_TIMEOUT_S = 1.0
#: The arm is still when every arm joint moves slower than this (rad/s; m/s for the torso): a motion is done, a
#: stop has ended.
STILL_SPEED = 0.02
#: A stop has ended when the arm has been still for this long (node clock) in joint states received after it.
STILL_FOR_S = 0.1
#: Seconds (node clock) a stop may take to bring the arm to rest; a stop from full speed takes under 2 s.
STOP_TIMEOUT_S = 5.0


class ClockStalledError(RuntimeError):
    """The node clock stopped advancing (e.g. ``use_sim_time`` and no ``/clock``): a wait cannot finish."""


class RosRobot:
    """:class:`glassloc_ros.arm.execution.Robot` over topics: ``joint_state_topic`` in, ``trajectory_topic`` and
    ``gripper_topic`` (trajectory_msgs/JointTrajectory) out.

    ``cancel`` ends a running motion wait (the caller then stops the arm, :meth:`stop`); ``motion_lock`` is held
    by whoever moves the arm (:meth:`take_arm`). A clock that stops for ``clock_stall_s`` of wall time ends a wait
    as a failure.
    """

    def __init__(
        self,
        node: Node,
        limits: TrajectoryLimits,
        *,
        goal_tolerance: float,
        trajectory_topic: str,
        gripper_topic: str,
        joint_state_topic: str,
        callback_group: CallbackGroup | None = None,
        clock_stall_s: float = 5.0,
    ) -> None:
        self.node = node
        self.limits = limits
        self.goal_tolerance = goal_tolerance
        self._lock = threading.Lock()
        self._js: dict[str, tuple[float, float]] = {}
        self._stamp = -np.inf
        self._sent: tuple[float, JointTrajectory] | None = None
        self.cancel = threading.Event()
        self.motion_lock = threading.Lock()
        self.clock_stall_s = clock_stall_s
        self.joint_state_timeout_s = JOINT_STATE_TIMEOUT_S
        self.failure = ""  # why the last wait ended early ("" = it did not), for the request's message
        self.traj_pub = node.create_publisher(JointTrajectoryMsg, trajectory_topic, 10)
        self.gripper_pub = node.create_publisher(JointTrajectoryMsg, gripper_topic, 10)
        node.create_subscription(JointState, joint_state_topic, self.on_joint_state, 50, callback_group=callback_group)

    # ------------------------------------------------------------------------------------------- state
    def now(self) -> float:
        """Node-clock time in seconds."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def wait_until(self, done: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> bool:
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

    def joint_state(self, names) -> tuple[np.ndarray, np.ndarray]:
        """(positions, velocities) of ``names``; ArmInputError if any has no state yet."""
        with self._lock:
            if not all(n in self._js for n in names):
                raise ArmInputError(f"no joint state for {[n for n in names if n not in self._js]}")
            return np.array([self._js[n][0] for n in names]), np.array([self._js[n][1] for n in names])

    def arm_positions(self) -> np.ndarray:
        return self.joint_state(ARM_JOINTS)[0]

    def gripper_width(self) -> float:
        """Sum of the finger joints (m); ArmInputError without a state."""
        return float(np.sum(self.joint_state(FINGER_JOINTS)[0]))

    def take_arm(self, wait_s: float = 5.0) -> bool:
        """Stop whatever motion is running and hold ``motion_lock`` (the caller releases it). False (lock not
        held) if no fresh joint state arrives within ``wait_s`` of wall time."""
        self.cancel.set()
        self.motion_lock.acquire()
        self.cancel.clear()
        deadline = time.monotonic() + wait_s
        while not self.have_state() and time.monotonic() < deadline:
            time.sleep(0.05)
        if not self.have_state():
            self.motion_lock.release()
            return False
        return True

    # ----------------------------------------------------------------------------------------- motion
    def send_trajectory(self, traj: JointTrajectory) -> None:
        self._sent = (self.now(), traj)
        self.traj_pub.publish(trajectory_to_msg(traj))

    def wait_trajectory(self, timeout_s: float) -> bool:
        """Wait until the sent trajectory is done (its duration passed, the arm at its end and still): True; False
        on a cancel, a silent robot or a stalled clock (``failure`` says which but a cancel) or the timeout. The
        arm is not stopped here: the caller stops it once (:func:`glassloc_ros.arm.execution.execute_plan`)."""
        t0, traj = self._sent
        goal = traj.positions[-1]
        self.failure = ""

        def done() -> bool:
            if self.cancel.is_set():
                return True
            if (age := self.state_age()) > self.joint_state_timeout_s:  # the robot went silent: stop waiting
                self.failure = f"no joint states from the robot for {age:.1f} s (the robot driver stopped?)"
                return True
            q, v = self.joint_state(ARM_JOINTS)
            done_time = self.now() - t0 >= traj.duration
            return bool(done_time and np.max(np.abs(q - goal)) < self.goal_tolerance and self._still(v))

        try:
            ok = self.wait_until(done, timeout_s - (self.now() - t0))
        except ClockStalledError as err:  # under use_sim_time a stopped simulator stops /clock too
            self.node.get_logger().error(str(err))
            self.failure = str(err)
            return False
        if self.failure:
            self.node.get_logger().error(f"motion stopped: {self.failure}")
            return False
        return ok and not self.cancel.is_set()

    @staticmethod
    def _still(v: np.ndarray) -> bool:
        return bool(np.max(np.abs(v)) < STILL_SPEED)

    def set_gripper(self, width_m: float, force_n: float) -> None:
        self.gripper_pub.publish(gripper_command_msg(width_m, force_n))

    def wait_gripper(self, timeout_s: float) -> float:
        """Wait until the fingers have been still for 0.2 s (stalled on an object or at the target)."""
        t0 = self.now()
        still_since: list[float] = []

        def settled() -> bool:
            if self.now() - t0 < min(0.3, timeout_s):
                return False
            _p, v = self.joint_state(FINGER_JOINTS)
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
        return self.gripper_width()

    def stop(self) -> None:
        """Stop the arm: an empty trajectory (the controller's stop and hold; the bridge's is a jerk-limited stop
        from its measured state), then wait until joint states received after it show the arm still for
        ``STILL_FOR_S``, so the caller answers with the arm at rest. A silent robot gets the empty trajectory and
        no wait; an arm still moving after ``STOP_TIMEOUT_S`` sets ``failure``.

        The stop is not planned here: planned from the last joint state, it would start where the arm was a
        message latency earlier, and the controller would pull the arm back there at several rad/s."""
        t_sent = self.now()
        self.traj_pub.publish(JointTrajectoryMsg(joint_names=list(ARM_JOINTS)))
        if self.state_age() > self.joint_state_timeout_s:
            return
        still_since: list[float] = []

        def at_rest() -> bool:
            if self.state_age() > self.joint_state_timeout_s:  # the robot went silent: nothing to wait for
                return True
            with self._lock:
                if self._stamp <= t_sent:  # no joint state since the stop was sent
                    return False
            if not self._still(self.joint_state(ARM_JOINTS)[1]):
                still_since.clear()
                return False
            if not still_since:
                still_since.append(self.now())
            return self.now() - still_since[0] >= STILL_FOR_S

        try:
            rested = self.wait_until(at_rest, STOP_TIMEOUT_S)
        except ClockStalledError as err:
            self.node.get_logger().error(str(err))
            self.failure = self.failure or str(err)
            return
        if not rested:
            speed = float(np.max(np.abs(self.joint_state(ARM_JOINTS)[1])))
            self.failure = self.failure or f"the arm still moved at {speed:.2f} rad/s {STOP_TIMEOUT_S:g} s after a stop"
            self.node.get_logger().error(self.failure)


class ObjectPoses:
    """The latest object array (visualization_msgs/MarkerArray) on ``topic``: the simulation bridge's
    ``sim/object_poses`` (object bounding shapes in ``base_frame`` and the base pose in ``world_frame``) or the grasp
    detector's ``perceived_objects`` (world frame). Only fresh arrays (at most ``max_age_s`` old, node clock) are
    used; a wait for one is up to ``max_age_s`` (at most 5 s), when they are ``required``."""

    def __init__(
        self,
        robot: RosRobot,
        topic: str,
        *,
        max_age_s: float,
        base_frame: str,
        world_frame: str,
        required: bool = True,
        callback_group: CallbackGroup | None = None,
    ) -> None:
        self.robot = robot
        self.topic = topic
        self.max_age_s = max_age_s
        self.required = required
        self.base_frame = base_frame
        self.world_frame = world_frame
        self._latest: tuple[float, MarkerArray] | None = None
        robot.node.create_subscription(MarkerArray, topic, self._on_objects, 5, callback_group=callback_group)

    def _on_objects(self, msg: MarkerArray) -> None:
        self._latest = (self.robot.now(), msg)

    def fresh(self) -> MarkerArray:
        """The latest array, waiting (at most ``max_age_s``, and 5 s) for one at most ``max_age_s`` old;
        TimeoutError / ClockStalledError if none comes."""
        ok = lambda: self._latest is not None and self.robot.now() - self._latest[0] <= self.max_age_s  # noqa: E731
        if not self.robot.wait_until(ok, min(self.max_age_s, 5.0)):  # a request waits seconds, not the whole age
            raise TimeoutError(f"no object poses on {self.topic} in the last {self.max_age_s} s")
        return self._latest[1]

    def received_since(self, t: float, timeout_s: float) -> bool:
        """Wait (node clock) until an array received at or after node-clock time ``t`` is here; False if none came."""
        return self.robot.wait_until(lambda: self._latest is not None and self._latest[0] >= t, timeout_s)

    def objects(self, T_world_base: np.ndarray | None = None) -> dict[str, Obstacle]:
        """Every object's bounding shape (base_link) by key (:func:`markers_to_objects`; ``T_world_base`` places
        arrays in the world frame that carry no base marker). Not ``required`` (perceived objects): none while no
        array at most ``max_age_s`` old is here, without waiting."""
        if self.required:
            msg = self.fresh()
        elif self._latest is not None and self.robot.now() - self._latest[0] <= self.max_age_s:
            msg = self._latest[1]
        else:
            return {}
        return markers_to_objects(msg, self.base_frame, world_frame=self.world_frame, T_world_base=T_world_base)

    def base_pose(self) -> np.ndarray:
        """(4, 4) T_world_base from the bridge's base marker; ArmInputError if it has none."""
        return base_pose_from_markers(self.fresh(), self.base_frame, self.world_frame, self.topic)
