"""``fetch_bridge``: the pybullet Fetch standing in for the robot.

Subscribes ``arm_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory; a new one replaces the running one; an
empty one stops: a jerk-limited stop from the measured state, then a hold,
:meth:`glassloc_sim.bridge.sim.FetchSim.stop`) and ``gripper_controller/command`` (JointTrajectory naming the finger
joints: positions = finger positions in metres, effort = force limit per finger in newtons). Publishes ``/joint_states``
at ``joint_state_rate_hz`` and ground-truth object poses on ``sim/object_poses`` (visualization_msgs/MarkerArray in
``world_frame``: per object ``ns`` = object key, id 0 an ARROW at the object's frame (the ground truth for evaluation),
id 1 its bounding shape (CYLINDER or CUBE at the shape's centre, ``scale`` = its size; the executor's collision
objects); plus ``ns`` = ``base_link``, id 0, the robot base's pose). Physics runs in its own thread at ``physics_hz`` x
``real_time_factor``; with ``publish_clock`` it publishes ``/clock`` (rosgraph_msgs/Clock, sim time from 0) at
``clock_rate_hz``, and with the standard ``use_sim_time`` it stamps every message with sim time.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Point, Pose, Quaternion
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from glassloc_ros.arm.description import FINGER_JOINTS
from glassloc_ros.geometry import yaw_transform
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.qos import STREAM_QOS
from glassloc_ros.world import load_world
from glassloc_sim.bridge.pick import object_name, object_obstacle
from glassloc_sim.bridge.sim import FetchSim, SimInputError

RCLError = _rclpy.RCLError  # what a publish raises once the context is shut down


def _pose(T: np.ndarray) -> Pose:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return Pose(
        position=Point(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


class FetchBridge(Node):
    def __init__(self, **node_kwargs) -> None:
        """``node_kwargs`` go to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``) for in-process use."""
        super().__init__("fetch_bridge", **node_kwargs)
        self.declare_parameter("scene_file", "")
        self.declare_parameter("physics_hz", 240.0)
        self.declare_parameter("real_time_factor", 1.0)
        self.declare_parameter("joint_state_rate_hz", 50.0)
        self.declare_parameter("object_pose_rate_hz", 10.0)
        self.declare_parameter("gui", False)
        self.declare_parameter("publish_clock", True)
        self.declare_parameter("clock_rate_hz", 100.0)
        self.declare_parameter("world_frame", "world")
        self.declare_parameter("base_xyz_yaw", list(load_world().base_xyz_yaw))  # config/world.yaml
        # Above the table (the 'left' capture viewpoint): the zero configuration sweeps the table top.
        self.declare_parameter("initial_positions", [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646])
        p = lambda n: self.get_parameter(n).value  # noqa: E731
        rtf = float(p("real_time_factor"))
        if not rtf > 0:
            raise ValueError("real_time_factor must be positive")
        scene = None
        if p("scene_file"):
            from glassloc_sim.scenes.spec import load_scene

            scene = load_scene(p("scene_file"))
        x, y, z, yaw = (float(v) for v in p("base_xyz_yaw"))
        T_world_base = yaw_transform(yaw, [x, y, z])
        self.sim = FetchSim(scene, T_world_base=T_world_base, physics_hz=float(p("physics_hz")), gui=bool(p("gui")))
        self.sim.set_arm_positions(np.asarray(p("initial_positions"), dtype=np.float64))
        self.rtf = rtf
        self.world_frame = p("world_frame")
        self.sim_stamps = bool(p("use_sim_time"))  # stamp with the physics' own time, not the node clock
        self._lock = threading.Lock()
        self._pending: list = []
        self.js_pub = self.create_publisher(JointState, "/joint_states", STREAM_QOS)
        self.obj_pub = self.create_publisher(MarkerArray, "sim/object_poses", STREAM_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", STREAM_QOS) if p("publish_clock") else None
        self.create_subscription(JointTrajectory, "arm_controller/joint_trajectory", self._on_arm, STREAM_QOS)
        self.create_subscription(JointTrajectory, "gripper_controller/command", self._on_gripper, STREAM_QOS)
        self._js_every = max(1, round(float(p("physics_hz")) / float(p("joint_state_rate_hz"))))
        self._obj_every = max(1, round(float(p("physics_hz")) / float(p("object_pose_rate_hz"))))
        self._clock_every = max(1, round(float(p("physics_hz")) / float(p("clock_rate_hz"))))
        self._running = True
        self._thread = threading.Thread(target=self._physics_loop, name="physics", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"Fetch bridge up: {len(self.sim.objects)} objects, {p('physics_hz')} Hz physics, real-time factor {rtf}"
        )

    # Callbacks only queue commands; the physics thread owns pybullet.
    def _on_arm(self, msg: JointTrajectory) -> None:
        with self._lock:
            self._pending.append(("arm", msg))

    def _on_gripper(self, msg: JointTrajectory) -> None:
        with self._lock:
            self._pending.append(("gripper", msg))

    def _apply(self, kind: str, msg: JointTrajectory) -> None:
        try:
            if kind == "arm":
                if not msg.points:
                    self.sim.stop()
                    self.get_logger().info("empty trajectory: jerk-limited stop from the measured state, then hold")
                    return
                t = np.array([pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 for pt in msg.points])
                P = np.array([pt.positions for pt in msg.points], dtype=np.float64)
                V = np.array([pt.velocities if pt.velocities else [0.0] * len(msg.joint_names) for pt in msg.points])
                self.sim.follow(t, P, V, tuple(msg.joint_names))
                self.get_logger().info(f"following {len(t)} points over {t[-1]:.2f} s")
            else:
                if list(msg.joint_names) != list(FINGER_JOINTS) or len(msg.points) != 1:
                    raise SimInputError(f"gripper command must name {FINGER_JOINTS} with one point")
                pt = msg.points[0]
                force = float(pt.effort[0]) if pt.effort else None
                self.sim.set_gripper_width(float(sum(pt.positions)), force_n=force)
        except (SimInputError, ValueError) as err:
            self.get_logger().error(f"rejected {kind} command: {err}")

    def _physics_loop(self) -> None:
        period = self.sim.dt / self.rtf
        n = 0
        next_t = time.monotonic()
        while self._running and rclpy.ok(context=self.context):
            with self._lock:
                pending, self._pending = self._pending, []
            for kind, msg in pending:
                self._apply(kind, msg)
            self.sim.step()
            n += 1
            try:
                self._publish(n)
            except RCLError:
                # Ctrl-C / SIGTERM shut the context down between the loop's check and a publish: a clean stop.
                if rclpy.ok(context=self.context):
                    raise
                break
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # far behind (slow machine): do not try to catch up in a burst
                next_t = time.monotonic()

    def _publish(self, n: int) -> None:
        """What physics step ``n`` publishes: /clock, /joint_states and the object markers, each at its rate."""
        if self.clock_pub is not None and n % self._clock_every == 0:
            self.clock_pub.publish(Clock(clock=self._sim_now().to_msg()))
        if n % self._js_every == 0:
            names, pos, vel, eff = self.sim.joint_state()
            js = JointState(name=names, position=pos.tolist(), velocity=vel.tolist(), effort=eff.tolist())
            js.header.stamp = self._stamp()
            self.js_pub.publish(js)
        if n % self._obj_every == 0:
            self.obj_pub.publish(self._object_markers())

    def _sim_now(self) -> Time:
        return Time(nanoseconds=round(self.sim.time_s * 1e9))

    def _stamp(self):
        return (self._sim_now() if self.sim_stamps else self.get_clock().now()).to_msg()

    def _object_markers(self) -> MarkerArray:
        """Ground truth in ``world_frame``: the base, each object's frame and its bounding shape."""
        arr = MarkerArray()
        stamp = self._stamp()

        def add(ns: str, id_: int, type_: int, T: np.ndarray, scale, rgba) -> None:
            m = Marker(ns=ns, id=id_, type=type_, action=Marker.ADD, pose=_pose(T))
            m.header.frame_id, m.header.stamp = self.world_frame, stamp
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
            m.color.r, m.color.g, m.color.b, m.color.a = rgba
            arr.markers.append(m)

        add("base_link", 0, Marker.ARROW, self.sim.T_world_base, (0.2, 0.02, 0.02), (0.2, 0.2, 0.9, 1.0))
        for key, T in self.sim.object_poses().items():
            add(key, 0, Marker.ARROW, T, (0.05, 0.005, 0.005), (0.9, 0.2, 0.2, 1.0))
            ob = object_obstacle(object_name(key), T, key=key)
            if ob.kind == "cylinder":
                r, h = ob.size
                add(key, 1, Marker.CYLINDER, ob.T_base_obj, (2 * r, 2 * r, h), (0.6, 0.8, 1.0, 0.4))
            else:
                add(key, 1, Marker.CUBE, ob.T_base_obj, ob.size, (0.6, 0.8, 1.0, 0.4))
        return arr

    def destroy_node(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.sim.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(FetchBridge, args)


if __name__ == "__main__":
    main()
