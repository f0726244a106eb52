"""``bag_record``: record topics of a running graph into a rosbag2 (mcap, metadata v9) with their QoS.

    bag_record -o OUTPUT_DIR [--max-messages N] [--duration S] TOPIC [TOPIC ...] [--ros-args ...]

Each topic is subscribed once a publisher appears, with the publishers' QoS (reliable / transient-local when all
publishers offer it) so latched light fields are not missed, and that QoS is written into the bag. Messages are
stored as the serialized bytes the middleware delivered, stamped with the receive time. Ctrl-C (SIGINT) or the
limits end the recording and finalise the bag.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from glassloc_ros.bag.store import BagError, BagWriter
from glassloc_ros.nodes.bag_common import message_class, qos_to_spec


class BagRecorder(Node):
    """Subscribes (raw) to the requested topics as they appear and writes every message to the bag."""

    def __init__(self, output: str, topics: list[str], max_messages: int = 0) -> None:
        super().__init__("bag_record")
        self._writer = BagWriter(output)
        self._wanted = [t if t.startswith("/") else f"/{t}" for t in topics]
        self._topic_subscriptions: dict[str, object] = {}
        self.max_messages = max_messages
        self.count = 0
        self.create_timer(0.1, self._discover)
        self.get_logger().info(f"recording {self._wanted} into {output}")

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in self._wanted:
            if topic in self._topic_subscriptions or topic not in types:
                continue
            msgtype = types[topic][0]
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            offered = [qos_to_spec(p.qos_profile) for p in publishers]
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
            qos = QoSProfile(
                depth=max(10, *(q.depth for q in offered)),
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
            self._writer.add_topic(topic, msgtype, offered)
            self._topic_subscriptions[topic] = self.create_subscription(
                message_class(msgtype), topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True
            )
            self.get_logger().info(f"subscribed {topic} [{msgtype}] ({len(publishers)} publisher(s))")

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.done:
            return
        self._writer.write(topic, self.get_clock().now().nanoseconds, data)
        self.count += 1

    @property
    def done(self) -> bool:
        return self.max_messages > 0 and self.count >= self.max_messages

    def close(self) -> None:
        self._writer.close()
        self.get_logger().info(f"wrote {self.count} message(s)")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="bag_record", description=__doc__.split("\n\n")[0])
    parser.add_argument("topics", nargs="+", help="topics to record")
    parser.add_argument("-o", "--output", required=True, help="new bag directory")
    parser.add_argument("--max-messages", type=int, default=0, help="stop after this many messages (0 = no limit)")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = no limit)")
    args = parser.parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    try:
        recorder = BagRecorder(args.output, args.topics, args.max_messages)
    except BagError as err:
        print(f"bag_record: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    deadline = time.monotonic() + args.duration if args.duration > 0 else float("inf")
    try:
        while rclpy.ok() and not recorder.done and time.monotonic() < deadline:
            rclpy.spin_once(recorder, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        recorder.close()
        recorder.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
