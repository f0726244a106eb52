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
