"""pytest fixtures for node and graph tests (registered by the workspace's root conftest.py)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context

from glassloc_ros.testing.graph import DomainLease, GraphHarness


@pytest.fixture(scope="session", autouse=True)
def _private_ros_domain() -> Iterator[int]:
    """Give the whole test session a domain id no concurrent run holds, and keep DDS on loopback."""
    lease = DomainLease()
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield lease.domain_id
    lease.release()


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One torch thread for a test module: on the shared 2-core machine two OpenMP threads spin against other
    jobs (measured about 4x more CPU time for the same training); restored afterwards."""
    import torch  # only the modules that ask for it pay for the import

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def ros_context() -> Iterator[Context]:
    """An initialised rclpy Context of its own for in-process node tests (tier b)."""
    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def graph(tmp_path) -> Iterator[GraphHarness]:
    """A GraphHarness on a test-unique domain; node logs are printed (pytest shows them on failure)."""
    with GraphHarness(tmp_path / "node_logs") as harness:
        try:
            yield harness
        finally:
            if harness.processes:
                print(harness.logs())
