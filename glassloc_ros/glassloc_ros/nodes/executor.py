"""A MultiThreadedExecutor that does not queue a waiting task twice (rclpy 7.1.x, ROS 2 Jazzy, ros2/rclpy#1452).

Jazzy's ``MultiThreadedExecutor._wait_for_ready_callbacks`` yields every task that is "not executing and not
done" before it waits for new work. A task that was just handed to the thread pool but has not started yet
matches that test, so it is yielded and submitted again, and again: the spinning thread never blocks, it
holds the GIL in a busy loop, the pool's queue grows to thousands of copies of the same task, and every real
callback waits behind them. Measured in ``lytro_driver`` (docs/lytro.md): with the stock executor
the ``/joint_states`` callback ran at a median 38 instead of 97 times a second, the pool queue held up to 6900
entries, and the newest buffered joint state lagged up to 21 s behind the stream, so the pose at the trigger
time was not available yet (3 of 4 captures failed). Upstream fixed it after the Jazzy wheels were built
(ros2/rclpy#1547, 2025-11); the PyPI wheels are 7.1.6.

:class:`NodeExecutor` keeps Jazzy's scheduling and only refuses to submit a task that is already waiting in
the pool; instead of spinning it waits (at most ``requeue_wait_s``) for a worker to pick a task up. A task
that started and then suspended (a coroutine awaiting a future) is not "waiting in the pool" and is resumed
as before.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.executors import (
    ConditionReachedException,
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
    TimeoutException,
)
from rclpy.task import Task


class NodeExecutor(MultiThreadedExecutor):
    """``MultiThreadedExecutor`` minus rclpy#1452's duplicate submissions (see the module docstring)."""

    def __init__(self, num_threads: int | None = None, *, requeue_wait_s: float = 0.005, **kwargs) -> None:
        super().__init__(num_threads=num_threads, **kwargs)
        self._requeue_wait_s = requeue_wait_s
        self._in_pool: set[Task] = set()  # submitted, not yet picked up by a worker
        self._in_pool_changed = threading.Condition()

    def _run_from_pool(self, task: Task) -> None:
        with self._in_pool_changed:
            self._in_pool.discard(task)
            self._in_pool_changed.notify_all()
        task()

    def _spin_once_impl(
        self,
        timeout_sec: float | None = None,
        wait_condition: Callable[[], bool] = lambda: False,
    ) -> None:
        try:
            handler, _entity, _node = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException, ConditionReachedException):
            return
        with self._in_pool_changed:
            if handler in self._in_pool:
                # Block instead of spinning: a worker taking any task up frees the GIL-starved pool.
                self._in_pool_changed.wait(self._requeue_wait_s)
                return
            self._in_pool.add(handler)
        self._executor.submit(self._run_from_pool, handler)
        if handler not in self._futures:  # a resumed coroutine task is offered once per resumption
            self._futures.append(handler)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()  # raise any exceptions, as MultiThreadedExecutor does
