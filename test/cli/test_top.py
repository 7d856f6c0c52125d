"""``vgd top``: the nodes' /diagnostics as a table."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import next_domain_id

from vgd_ros.cli.top import status_line

pytestmark = pytest.mark.ros


def test_a_status_line_sums_rates_and_totals_over_inputs():
    values = {
        "in cam00 Hz": "30.0", "in cam01 Hz": "29.0", "out silhouettes Hz": "29.5",
        "in cam00": "300", "lost cam00": "4", "lost cam01": "1", "dropped cam00": "2",
        "partial sets": "1", "ms foreground": "4.25", "busy": "0.5",
    }  # fmt: skip
    line = status_line("/camera_ingest", 1, "falling behind: stage 'foreground'", values)
    first, second = line.splitlines()
    assert "in    59.0 Hz" in first
    assert "out   29.5 Hz" in first
    assert "lost     5" in first
    assert "dropped     2" in first
    assert "foreground 4.2" in first
    assert "WARN" in first
    assert second.strip() == "falling behind: stage 'foreground'"


def test_top_once_shows_every_running_node(ros_context_on):
    domain_id, context = ros_context_on
    from rclpy.executors import SingleThreadedExecutor

    from vgd_ros.graph import create_nodes
    from vgd_ros.nodes.common import SpinThread

    nodes = create_nodes(context, names=["decomposition", "loose_limbed_model"])
    spinner = SpinThread(SingleThreadedExecutor(context=context), nodes)
    spinner.start()
    try:
        out = subprocess.run(
            [sys.executable, "-m", "vgd_ros.cli.main", "top", "--once", "--timeout", "30"],
            env={**os.environ, "ROS_DOMAIN_ID": str(domain_id)},
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        spinner.stop()
        for node in nodes:
            node.destroy_node()
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert any(line.startswith("/decomposition ") and " OK " in line for line in lines)
    assert any(line.startswith("/loose_limbed_model ") for line in lines)


def test_top_once_without_a_graph_says_so(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "vgd_ros.cli.main", "top", "--once", "--timeout", "1"],
        env={**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())},
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 1
    assert "no status on /diagnostics in 1 s" in out.stderr


@pytest.fixture
def ros_context_on():
    """An initialized rclpy Context and its domain id."""
    import rclpy
    from rclpy.context import Context

    domain_id = next_domain_id()
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield domain_id, context
    finally:
        context.try_shutdown()
