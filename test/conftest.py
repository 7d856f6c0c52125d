"""Shared fixtures: an isolated ROS 2 context per test, on a domain id of its own."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator

import pytest

# Each pytest process gets its own block of domain ids so parallel runs (and a second checkout's
# CI) never see each other's traffic; every test then takes the next id of the block.
_DOMAIN_IDS = itertools.count(1 + (os.getpid() % 20) * 5)


def next_domain_id() -> int:
    return 1 + (next(_DOMAIN_IDS) - 1) % 100


@pytest.fixture
def ros_context() -> Iterator[object]:
    """An initialized rclpy Context, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def spin_until(ros_context) -> Callable[..., bool]:
    """``spin_until(nodes, condition, timeout_s)``: spin until ``condition()`` or the timeout."""
    import time

    from rclpy.executors import SingleThreadedExecutor

    def spin(nodes, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        executor = SingleThreadedExecutor(context=ros_context)
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        try:
            while not condition() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            return condition()
        finally:
            executor.shutdown()

    return spin
