"""Thin rclpy nodes: convert messages to core types, call the core, convert back."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from glassloc_ros.nodes.executor import NodeExecutor


def run_node(make_node: Callable[[], Node], args: list[str] | None = None, *, threads: int = 1) -> None:
    """The Jazzy ``main()`` pattern shared by every node: init, spin, clean shutdown on Ctrl-C or SIGTERM.

    ``threads > 1`` spins a :class:`~glassloc_ros.nodes.executor.NodeExecutor` (a MultiThreadedExecutor without
    Jazzy's duplicate-submission bug, rclpy#1452), for nodes whose long service calls must not block their
    subscriptions or a stop request (use a ReentrantCallbackGroup in the node for that).
    """
    rclpy.init(args=args)
    node = None
    executor = NodeExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
    try:
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
