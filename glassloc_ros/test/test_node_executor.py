"""NodeExecutor: a task waiting for a pool worker is submitted once (rclpy#1452), and callbacks still run.

The setup makes Jazzy's bug deterministic: every pool worker is held by a blocking timer callback, then a
message arrives. Its task cannot start, so the spinning thread offers it again and again; the stock
``MultiThreadedExecutor`` submits it on every offer (hundreds of times in 0.5 s), ``NodeExecutor`` once.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import pytest
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Int32

from glassloc_ros.nodes.executor import NodeExecutor

THREADS = 2


def count_submissions(executor) -> Counter:
    """Wrap the executor's thread pool so every submit is counted per task."""
    counts: Counter = Counter()
    pool_submit = executor._executor.submit

    def submit(fn, *args, **kwargs):
        counts[id(args[0]) if args else id(fn)] += 1
        return pool_submit(fn, *args, **kwargs)

    executor._executor.submit = submit
    return counts


def run_blocked_pool(executor_cls, ros_context) -> tuple[Counter, list[int], float]:
    """Hold every worker, publish one message, release after 0.5 s; return submissions and received data."""
    node = Node("executor_probe", context=ros_context)
    release, busy = threading.Event(), threading.Semaphore(0)
    received: list[int] = []
    got = threading.Event()

    def hold_worker(timer_box: list) -> None:
        timer_box[0].cancel()
        busy.release()
        release.wait(10)

    for _ in range(THREADS):
        box: list = []
        box.append(node.create_timer(0.01, lambda b=box: hold_worker(b), MutuallyExclusiveCallbackGroup()))
    node.create_subscription(
        Int32, "probe", lambda m: (received.append(m.data), got.set()), 10,
        callback_group=MutuallyExclusiveCallbackGroup(),
    )  # fmt: skip
    pub_node = Node("executor_probe_pub", context=ros_context)
    pub = pub_node.create_publisher(Int32, "probe", 10)
    executor = executor_cls(num_threads=THREADS, context=ros_context)
    counts = count_submissions(executor)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        for _ in range(THREADS):
            assert busy.acquire(timeout=10), "the timers did not occupy the workers"
        deadline = time.monotonic() + 10
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.publish(Int32(data=7))
        time.sleep(0.5)  # the message's task waits in the pool: count how often it is submitted
        t0 = time.monotonic()
        release.set()
        assert got.wait(10), "the subscription callback never ran"
        latency = time.monotonic() - t0
    finally:
        release.set()
        executor.shutdown(timeout_sec=5)
        spinner.join(timeout=5)
        node.destroy_node()
        pub_node.destroy_node()
    return counts, received, latency


def test_waiting_task_is_submitted_once_and_runs(ros_context):
    counts, received, latency = run_blocked_pool(NodeExecutor, ros_context)
    assert received == [7]
    # Each timer task and the message's task: one submission each (the blocked timers fired once).
    assert max(counts.values()) == 1, counts
    assert latency < 1.0


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="rclpy#1452: Jazzy's MultiThreadedExecutor (rclpy 7.1.6) submits a task again on every spin while it "
    "waits for a pool worker; fixed upstream in ros2/rclpy#1547. When this passes, the installed rclpy has the "
    "fix and NodeExecutor can go.",
)
def test_stock_executor_submits_a_waiting_task_once(ros_context):
    """The behaviour NodeExecutor provides, asked of rclpy's own executor: expected to fail while the bug lasts."""
    counts, received, _ = run_blocked_pool(MultiThreadedExecutor, ros_context)
    assert received == [7]
    assert max(counts.values()) == 1, counts
