"""The ``decomposition`` node in-process: every grid answered with the source stamp, bad grids
logged once per cause and skipped without stopping the node."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vgd_ros.core.types import GridGeometry, OccupancyGrid

pytestmark = pytest.mark.ros

RES = 0.02


def grid_msg(mask: np.ndarray, stamp_ns: int):
    from vgd_ros.conversions.grid import occupancy_to_msg

    geometry = GridGeometry(origin=np.array([-0.3, -0.2, 0.0]), resolution=RES, shape=mask.shape)
    grid = OccupancyGrid(stamp_ns, geometry, mask.astype(np.float32), 0.5)
    return occupancy_to_msg(grid, frame_id="world")


def two_balls() -> np.ndarray:
    idx = np.indices((32, 20, 20)).reshape(3, -1).T
    mask = (np.linalg.norm(idx - (8, 10, 10), axis=1) <= 5.5) | (
        np.linalg.norm(idx - (23, 10, 10), axis=1) <= 5.5
    )
    return mask.reshape(32, 20, 20)


class Probe:
    """A node that publishes grids and records the decomposition node's outputs by stamp."""

    def __init__(self, context) -> None:
        from rclpy.node import Node
        from vgd_msgs.msg import EllipsoidArray, JointArray, OccupancyGrid3D
        from visualization_msgs.msg import MarkerArray

        from vgd_ros.nodes.common import RELIABLE_QOS

        self.node = Node("decomposition_probe", context=context)
        self.pub = self.node.create_publisher(OccupancyGrid3D, "occupancy", RELIABLE_QOS)
        self.ellipsoids: dict[int, object] = {}
        self.joints: dict[int, object] = {}
        self.markers: list[object] = []
        self.node.create_subscription(
            EllipsoidArray, "ellipsoids", lambda m: self._keep(self.ellipsoids, m), RELIABLE_QOS
        )
        self.node.create_subscription(
            JointArray, "joints", lambda m: self._keep(self.joints, m), RELIABLE_QOS
        )
        self.node.create_subscription(MarkerArray, "markers", self.markers.append, RELIABLE_QOS)

    @staticmethod
    def _keep(store: dict, msg) -> None:
        stamp = msg.header.stamp
        store[stamp.sec * 10**9 + stamp.nanosec] = msg

    def matched(self) -> bool:
        return self.pub.get_subscription_count() > 0 and all(
            self.node.count_publishers(t) > 0 for t in ("ellipsoids", "joints", "markers")
        )


@pytest.fixture
def graph(ros_context, spin_until):
    from vgd_ros.core.decomposition.vgd import decompose
    from vgd_ros.nodes.decomposition import DecompositionNode

    # Compile the kernels here: with a cold numba cache that takes longer than a spin's timeout.
    geometry = GridGeometry(origin=np.zeros(3), resolution=RES, shape=(32, 20, 20))
    decompose(OccupancyGrid(0, geometry, two_balls().astype(np.float32), 0.5))
    node = DecompositionNode(context=ros_context)
    probe = Probe(ros_context)
    warnings: list[str] = []
    # Record what the node logs through its once-per-cause problem log.
    node.problems._logger = type("Recorder", (), {"warning": staticmethod(warnings.append)})()
    assert spin_until([node, probe.node], probe.matched), "the endpoints never matched"
    try:
        yield node, probe, warnings
    finally:
        probe.node.destroy_node()
        node.destroy_node()


def test_empty_grid_gives_empty_arrays_with_the_source_stamp(graph, spin_until) -> None:
    from visualization_msgs.msg import Marker

    node, probe, _ = graph
    before, stamp = 1_700_000_000_000_000_000, 1_700_000_000_123_456_789
    probe.pub.publish(grid_msg(two_balls(), before))
    probe.pub.publish(grid_msg(np.zeros((10, 12, 14), dtype=bool), stamp))
    assert spin_until(
        [node, probe.node],
        lambda: stamp in probe.ellipsoids and stamp in probe.joints and len(probe.markers) >= 2,
    )
    ellipsoids, joints = probe.ellipsoids[stamp], probe.joints[stamp]
    assert list(ellipsoids.ellipsoids) == []
    assert list(joints.joints) == []
    assert ellipsoids.header.frame_id == joints.header.frame_id == "world"
    assert len(probe.ellipsoids[before].ellipsoids) == 2
    # The two balls' markers are cleared, and nothing is drawn in their place.
    first, last = probe.markers[0], probe.markers[-1]
    assert sum(m.type == Marker.SPHERE for m in first.markers) == 2
    assert last.markers[0].action == Marker.DELETEALL
    assert not any(m.type == Marker.SPHERE or len(m.points) for m in last.markers[1:])
    assert all(
        (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(stamp, 10**9) for m in last.markers
    )


def test_malformed_grids_are_logged_once_per_cause_and_skipped(graph, spin_until) -> None:
    node, probe, warnings = graph
    good = two_balls()
    wrong_size = grid_msg(good, 10)
    wrong_size.size_x -= 1  # data no longer matches the dimensions
    nan_resolution = grid_msg(good, 20)
    nan_resolution.resolution = math.nan
    for msg in (wrong_size, nan_resolution, wrong_size, nan_resolution):
        probe.pub.publish(msg)
    probe.pub.publish(grid_msg(good, 30))  # the node keeps working after the bad ones

    assert spin_until([node, probe.node], lambda: 30 in probe.ellipsoids and 30 in probe.joints)
    assert spin_until([node, probe.node], lambda: node.problems.total == 4)
    assert node.problems.counts == {"grid:probability": 2, "grid:resolution": 2}
    assert len(warnings) == 2, warnings
    assert "probability has" in warnings[0]
    assert "resolution nan" in warnings[1]
    assert not {10, 20} & (set(probe.ellipsoids) | set(probe.joints))
    result = probe.ellipsoids[30]
    assert len(result.ellipsoids) == 2
    centres = sorted(e.center.x for e in result.ellipsoids)
    np.testing.assert_allclose(centres, [-0.3 + 8 * RES, -0.3 + 23 * RES], atol=1e-9)
    assert list(probe.joints[30].joints) == []  # two separate balls


def test_a_grid_stamped_before_1970_is_logged_once_and_skipped(graph, spin_until) -> None:
    node, probe, warnings = graph
    bad = grid_msg(two_balls(), 0)
    bad.header.stamp.sec = -5
    for _ in range(2):
        node._on_grid(bad)  # in the callback's thread: a raise would end the executor
    probe.pub.publish(grid_msg(two_balls(), 40))
    assert spin_until([node, probe.node], lambda: 40 in probe.ellipsoids)
    assert node.problems.counts == {"stamp-negative:occupancy": 2}
    (line,) = warnings
    assert "occupancy: header.stamp sec -5 nanosec 0 is before 1970" in line
