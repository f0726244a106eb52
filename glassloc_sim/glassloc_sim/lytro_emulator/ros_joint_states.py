"""The emulator's only ROS part: a ``/joint_states`` subscriber that feeds :class:`JointStatePose`.

It runs its own rclpy context, node (``lytro_emulator``) and executor thread, so the TCP server stays a plain
Python program; ``lytro_emulator --scene ... --ros`` starts it. DDS discovery follows the environment
(``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` as everywhere in this project).
"""

from __future__ import annotations

import contextlib
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from glassloc_sim.lytro_emulator.scene_source import JointStatePose, LiveObjects


class JointStateListener:
    """Subscribe ``topic`` and add every sample (header stamp, names, positions) to ``pose``'s buffer; with
    ``live``, also the bridge's object poses (``objects_topic``, visualization_msgs/MarkerArray: per object ``ns``
    its key, id 0 its frame), so the renders follow the simulated world."""

    def __init__(
        self,
        pose: JointStatePose,
        *,
        topic: str = "/joint_states",
        node_name: str = "lytro_emulator",
        live: LiveObjects | None = None,
        objects_topic: str = "sim/object_poses",
    ) -> None:
        self.pose = pose
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.received = 0
        self.node.create_subscription(JointState, topic, self._on_joint_state, 100)
        self.live = live
        if live is not None:
            self.node.create_subscription(MarkerArray, objects_topic, self._on_objects, 5)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="joint-states", daemon=True)
        self._thread.start()
        self.node.get_logger().info(f"buffering {topic} for the camera pose at each trigger")

    def _on_joint_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.pose.add(stamp, list(msg.name), list(msg.position))
        self.received += 1

    def _on_objects(self, msg: MarkerArray) -> None:
        from glassloc_ros.nodes.conversions import pose_to_matrix

        poses = {m.ns: pose_to_matrix(m.pose) for m in msg.markers if m.id == 0 and m.ns != "base_link"}
        self.live.update(poses)

    def _spin(self) -> None:
        with contextlib.suppress(ExternalShutdownException):
            self.executor.spin()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)
