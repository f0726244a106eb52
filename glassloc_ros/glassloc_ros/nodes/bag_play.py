"""``bag_play``: replay a rosbag2 into the graph with its original timing, publishing the recorded bytes.

    bag_play BAG_DIR [--rate R] [--loop] [--topics T ...] [--wait-for-subscribers N] [--ros-args -r /a:=/b]

Publishers use the QoS recorded in the bag (so a transient-local light-field topic stays latched). The recorded
spacing between messages is kept, divided by ``--rate``. Remap topics with the usual ``--ros-args -r``.
Every chunk's CRC-32 is checked as the bag is read, before anything is published: a bag with a damaged chunk is
refused (exit 2, naming the bag and the chunk), never replayed in part; the bag file is only read. A bag whose
chunks carry no CRC (written by another tool without checksums) is played with a warning that damage in it cannot
be detected.
Exit codes: 0 done, 2 the bag cannot be read (unknown type, truncated, a chunk failing its checksum, missing).
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from glassloc_ros.bag.store import BagError, BagReader, playback_schedule
from glassloc_ros.nodes.bag_common import message_class, spec_to_qos
from glassloc_ros.nodes.qos import STREAM_QOS


class BagPlayer(Node):
    """Publishes a bag's serialized messages on their topics at the recorded pace."""

    def __init__(self, path: str, topics: list[str] | None = None) -> None:
        super().__init__("bag_play")
        self._reader = BagReader(path)
        self._topic_publishers = {}
        for summary in self._reader.topics():
            if topics and summary.topic not in topics:
                continue
            qos = spec_to_qos(summary.qos[0]) if summary.qos else STREAM_QOS
            self._topic_publishers[summary.topic] = self.create_publisher(
                message_class(summary.msgtype), summary.topic, qos
            )
        if self._reader.unverified_chunks:
            self.get_logger().warning(
                f"bag '{path}': {self._reader.unverified_chunks} chunk(s) carry no CRC (written without checksums): "
                "damage inside them cannot be detected"
            )
        self.get_logger().info(f"playing {path}: {sorted(self._topic_publishers)}")

    def wait_for_subscribers(self, count: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(
            p.get_subscription_count() < count for p in self._topic_publishers.values()
        ):
            rclpy.spin_once(self, timeout_sec=0.05)

    def play(self, rate: float) -> int:
        messages = [m for m in self._reader.messages(list(self._topic_publishers))]
        due = playback_schedule([m.timestamp_ns for m in messages], rate)
        start = time.monotonic()
        for message, at in zip(messages, due, strict=True):
            while (delay := start + at - time.monotonic()) > 0:
                rclpy.spin_once(self, timeout_sec=min(delay, 0.05))
            self._topic_publishers[message.topic].publish(message.data)
        return len(messages)

    def close(self) -> None:
        self._reader.close()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog="bag_play", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="rosbag2 directory")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor (2 = twice as fast)")
    parser.add_argument("--loop", action="store_true", help="play again from the start until interrupted")
    parser.add_argument("--topics", nargs="*", default=None, help="only these topics")
    parser.add_argument(
        "--wait-for-subscribers",
        type=int,
        default=0,
        metavar="N",
        help="before playing, wait until every topic has N subscribers (at most --wait-timeout)",
    )
    parser.add_argument("--wait-timeout", type=float, default=10.0)
    parser.add_argument("--linger", type=float, default=1.0, help="seconds to stay up after the last message")
    args = parser.parse_args(remove_ros_args(argv)[1:])
    if not args.rate > 0:
        parser.error("--rate must be positive")
    rclpy.init(args=argv)
    try:
        player = BagPlayer(args.bag, args.topics)
    except BagError as err:
        print(f"bag_play: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    code = 0
    try:
        if args.wait_for_subscribers:
            player.wait_for_subscribers(args.wait_for_subscribers, args.wait_timeout)
        while True:
            n = player.play(args.rate)
            player.get_logger().info(f"published {n} message(s)")
            if not args.loop:
                break
        end = time.monotonic() + args.linger
        while time.monotonic() < end:
            rclpy.spin_once(player, timeout_sec=0.05)
    except BagError as err:
        print(f"bag_play: {err}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        player.close()
        player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
