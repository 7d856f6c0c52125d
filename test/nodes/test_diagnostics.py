"""/diagnostics: a node's counters once a second, and one warning per episode of falling behind."""

from __future__ import annotations

import pytest
from camera_inputs import SECOND, calibration, mask_image, small_rig, warnings_about

pytestmark = pytest.mark.ros

FRAME = SECOND // 10


def _info(sequence: int, publisher: int = 1) -> dict:
    return {
        "source_timestamp": 0, "received_timestamp": 0, "reception_sequence_number": None,
        "publication_sequence_number": sequence, "publisher_gid": {"data": [publisher] * 16},
    }  # fmt: skip


@pytest.fixture
def ingest(ros_context):
    from vgd_ros.nodes.camera_ingest import CameraIngestNode

    node = CameraIngestNode(context=ros_context)
    node._on_calibration(calibration(small_rig()))
    yield node
    node.destroy_node()


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_ingest_counts_images_lost_on_the_way_per_camera_and_publisher(ingest) -> None:
    for i, sequence in enumerate((1, 2, 5, 6)):  # 3 and 4 lost
        ingest._on_image("cam00", mask_image(i * FRAME), _info(sequence))
    ingest._on_image("cam01", mask_image(0), _info(7, publisher=2))  # its own numbering
    ingest._on_image("cam01", mask_image(FRAME), _info(8, publisher=2))
    values = _values(ingest.diagnostics.publish())
    assert values["lost cam00"] == "2"
    assert "lost cam01" not in values
    assert values["in cam00"] == "4"
    assert values["in cam01"] == "2"
    assert {"dropped cam00", "partial sets", "queue images", "ms foreground"} <= set(values)


def test_falling_behind_warns_once_per_episode_naming_the_stage(ingest, capfd) -> None:
    diagnostics = ingest.diagnostics
    capfd.readouterr()
    for _ in range(2):  # two busy periods: one episode
        diagnostics.stage_s["foreground"] += 60.0
        diagnostics.stage_calls["foreground"] += 1
        status = diagnostics.publish()
        assert status.level == status.WARN
    assert "stage 'foreground'" in status.message
    assert diagnostics.behind_episodes == 1
    assert diagnostics.publish().level == status.OK  # caught up
    diagnostics.stage_s["publish"] += 60.0
    diagnostics.stage_calls["publish"] += 1
    assert diagnostics.publish().level == status.WARN
    warnings = warnings_about(capfd.readouterr().err, "falling behind")
    assert len(warnings) == 2
    assert "stage 'foreground'" in warnings[0]
    assert "stage 'publish'" in warnings[1]
    assert diagnostics.behind_episodes == 2


def test_every_node_publishes_on_diagnostics(ros_context, spin_until) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from vgd_ros.graph import create_nodes

    nodes = create_nodes(ros_context)
    probe = Node("diagnostics_probe", context=ros_context)
    seen: set[str] = set()
    probe.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: seen.update(s.hardware_id for s in m.status), 10
    )
    names = {node.get_name() for node in nodes}
    try:
        assert spin_until([*nodes, probe], lambda: names <= seen, timeout_s=20.0)
        summary = nodes[0].diagnostics.summary()
        assert summary.startswith("camera_ingest: ")
        assert "behind 0 time(s)" in summary
    finally:
        for node in (*nodes, probe):
            node.destroy_node()
