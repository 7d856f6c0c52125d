"""Messages that ended the graph, through DDS to nodes spun in one executor as ``vgd graph``
spins them: each is refused naming its field, the executor keeps spinning, the nodes go on."""

from __future__ import annotations

import pytest
from camera_inputs import calibration, small_rig
from test_fuzzed_messages import GRID, two_balls_grid

pytestmark = pytest.mark.ros


def publisher(context, msg_type, topic: str, qos):
    from rclpy.node import Node

    node = Node("fault_source", context=context)
    return node, node.create_publisher(msg_type, topic, qos)


def record_warnings(node) -> list[str]:
    lines: list[str] = []
    node.problems._logger = type("Recorder", (), {"warning": staticmethod(lines.append)})()
    return lines


def test_a_camera_name_that_is_no_topic_name_is_refused_by_every_node(
    ros_context, spin_until
) -> None:
    from rclpy.parameter import Parameter
    from vgd_msgs.msg import RigCalibration

    from vgd_ros.nodes.camera_ingest import CameraIngestNode
    from vgd_ros.nodes.common import LATCHED_QOS
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    # A threshold the 3-camera rig can reach: its only problems are the bad names.
    params = {**GRID, "fusion.threshold": 0.6}
    overrides = [Parameter(n, value=v) for n, v in params.items()]
    ingest = CameraIngestNode(context=ros_context)
    fusion = OccupancyFusionNode(context=ros_context, parameter_overrides=overrides)
    source, pub = publisher(ros_context, RigCalibration, "rig_calibration", LATCHED_QOS)
    nodes = [ingest, fusion, source]
    try:
        for bad_name in ("cam 01", "1cam"):
            bad = calibration(small_rig())
            bad.camera_names[1] = bad_name
            pub.publish(bad)
            assert spin_until(
                nodes,
                lambda n=bad_name: all(
                    any(repr(n) in k for k in node.problems.counts) for node in (ingest, fusion)
                ),
            )
        pub.publish(calibration(small_rig()))
        assert spin_until(nodes, lambda: ingest.stage is not None and fusion.fusion is not None)
        for node in (ingest, fusion):
            assert all(k.startswith("calibration:camera ") for k in node.problems.counts), (
                node.problems.counts
            )
        assert ingest.stage.names == ("cam00", "cam01", "cam02")
    finally:
        for node in nodes:
            node.destroy_node()


def test_a_callback_that_raises_is_logged_once_and_the_node_goes_on(
    ros_context, spin_until, monkeypatch
) -> None:
    from vgd_msgs.msg import EllipsoidArray, OccupancyGrid3D

    import vgd_ros.nodes.decomposition as module
    from vgd_ros.nodes.common import RELIABLE_QOS

    real, calls = module.decompose, []

    def fails_twice(grid, params):
        calls.append(grid.stamp_ns)
        if len(calls) <= 2:
            raise RuntimeError("decomposition of stamp 7 failed")
        return real(grid, params)

    monkeypatch.setattr(module, "decompose", fails_twice)
    node = module.DecompositionNode(context=ros_context)
    warnings = record_warnings(node)
    source, pub = publisher(ros_context, OccupancyGrid3D, "occupancy", RELIABLE_QOS)
    answers: list[int] = []
    source.create_subscription(
        EllipsoidArray, "ellipsoids", lambda m: answers.append(m.header.stamp.sec), RELIABLE_QOS
    )
    nodes = [node, source]
    try:
        assert spin_until(nodes, lambda: pub.get_subscription_count() > 0)
        for second in (1, 2, 3):
            pub.publish(two_balls_grid(second * 10**9))
        assert spin_until(nodes, lambda: answers == [3])
        (cause,) = node.problems.counts
        assert node.problems.counts[cause] == 2
        (line,) = warnings
        assert line.startswith("occupancy: RuntimeError: decomposition of stamp 7 failed (at ")
        assert "message skipped, the node goes on" in line
    finally:
        for n in nodes:
            n.destroy_node()


def test_a_grid_of_absurd_resolution_is_refused_before_the_model(ros_context, spin_until):
    from vgd_msgs.msg import LooseLimbedModel, OccupancyGrid3D

    from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
    from vgd_ros.nodes.decomposition import DecompositionNode
    from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode

    decomposition = DecompositionNode(context=ros_context)
    model = LooseLimbedModelNode(context=ros_context)
    source, pub = publisher(ros_context, OccupancyGrid3D, "occupancy", RELIABLE_QOS)
    models: list[int] = []
    source.create_subscription(
        LooseLimbedModel, "loose_limbed_model", lambda m: models.append(m.header.stamp.sec),
        LATCHED_QOS,
    )  # fmt: skip
    nodes = [decomposition, model, source]
    try:
        assert spin_until(nodes, lambda: pub.get_subscription_count() > 0)
        tiny = two_balls_grid(1 * 10**9)
        tiny.resolution = 1e-300
        pub.publish(tiny)
        pub.publish(two_balls_grid(2 * 10**9))
        assert spin_until(nodes, lambda: models == [2])
        assert decomposition.problems.counts == {"grid:resolution": 1}
        assert model.problems.counts == {}
    finally:
        for node in nodes:
            node.destroy_node()
