"""``fetch_bridge``: the pybullet Fetch standing in for the robot.

Subscribes ``arm_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory; a new one replaces the running
one, an empty one stops and holds) and ``gripper_controller/command`` (JointTrajectory naming the finger joints:
positions = finger positions in metres, effort = force limit per finger in newtons). Publishes ``/joint_states``
at ``joint_state_rate_hz`` and ground-truth object poses (visualization_msgs/MarkerArray, ns = object key, in
``world_frame``) on ``sim/object_poses``. Physics runs in its own thread at ``physics_hz`` x ``real_time_factor``.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Point, Pose, Quaternion
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from glassloc_ros.arm.description import FINGER_JOINTS
from glassloc_sim.bridge.sim import DEFAULT_T_WORLD_BASE, FetchSim, SimInputError


def _pose(T: np.ndarray) -> Pose:
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    return Pose(
        position=Point(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


class FetchBridge(Node):
    def __init__(self) -> None:
        super().__init__("fetch_bridge")
        self.declare_parameter("scene_file", "")
        self.declare_parameter("physics_hz", 240.0)
        self.declare_parameter("real_time_factor", 1.0)
        self.declare_parameter("joint_state_rate_hz", 50.0)
        self.declare_parameter("object_pose_rate_hz", 10.0)
        self.declare_parameter("gui", False)
        self.declare_parameter("world_frame", "world")
        self.declare_parameter("base_xyz_yaw", [float(DEFAULT_T_WORLD_BASE[0, 3]), -0.72, -0.73, np.pi / 2])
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
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
        T[:3, 3] = [x, y, z]
        self.sim = FetchSim(scene, T_world_base=T, physics_hz=float(p("physics_hz")), gui=bool(p("gui")))
        self.sim.set_arm_positions(np.asarray(p("initial_positions"), dtype=np.float64))
        self.rtf = rtf
        self.world_frame = p("world_frame")
        self._lock = threading.Lock()
        self._pending: list = []
        self.js_pub = self.create_publisher(JointState, "/joint_states", 10)
        self.obj_pub = self.create_publisher(MarkerArray, "sim/object_poses", 10)
        self.create_subscription(JointTrajectory, "arm_controller/joint_trajectory", self._on_arm, 10)
        self.create_subscription(JointTrajectory, "gripper_controller/command", self._on_gripper, 10)
        self._js_every = max(1, round(float(p("physics_hz")) / float(p("joint_state_rate_hz"))))
        self._obj_every = max(1, round(float(p("physics_hz")) / float(p("object_pose_rate_hz"))))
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
                    self.get_logger().info("empty trajectory: stop and hold")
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
            if n % self._js_every == 0:
                names, pos, vel, eff = self.sim.joint_state()
                js = JointState(name=names, position=pos.tolist(), velocity=vel.tolist(), effort=eff.tolist())
                js.header.stamp = self.get_clock().now().to_msg()
                self.js_pub.publish(js)
            if n % self._obj_every == 0 and self.sim.objects:
                arr = MarkerArray()
                stamp = self.get_clock().now().to_msg()
                for k, (key, T) in enumerate(self.sim.object_poses().items()):
                    m = Marker(ns=key, id=k, type=Marker.CYLINDER, pose=_pose(T))
                    m.header.frame_id = self.world_frame
                    m.header.stamp = stamp
                    arr.markers.append(m)
                self.obj_pub.publish(arr)
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # far behind (slow machine): do not try to catch up in a burst
                next_t = time.monotonic()

    def destroy_node(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.sim.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    node = FetchBridge()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
