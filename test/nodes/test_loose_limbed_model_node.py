"""The ``loose_limbed_model`` node in-process: ellipsoids and labelled voxels paired by stamp; a
malformed or unpaired message costs only its frame."""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import Recorder, warnings_about
from rclpy.parameter import Parameter

from vgd_ros.core.types import GridGeometry, OccupancyGrid

pytestmark = pytest.mark.ros

FRAME = 100_000_000


def frame_msgs(stamp_ns: int, shift: int):
    """The decomposition's messages (ellipsoids, joints, labelled voxels) of two balls moved
    ``shift`` voxels along x; the model takes the first and the last."""
    from vgd_ros.conversions.grid import labelled_voxels_to_cloud
    from vgd_ros.conversions.parts import ellipsoids_to_msg, joints_to_msg
    from vgd_ros.core.decomposition.labels import ellipsoid_voxels
    from vgd_ros.core.decomposition.vgd import decompose

    idx = np.indices((40, 20, 20)).reshape(3, -1).T
    mask = (np.linalg.norm(idx - (8 + shift, 10, 10), axis=1) <= 5.5) | (
        np.linalg.norm(idx - (19 + shift, 10, 10), axis=1) <= 5.5
    )
    geometry = GridGeometry(origin=np.zeros(3), resolution=0.02, shape=(40, 20, 20))
    grid = OccupancyGrid(stamp_ns, geometry, mask.reshape(40, 20, 20).astype(np.float32), 0.5)
    result = decompose(grid)
    return (
        ellipsoids_to_msg(result, frame_id="world"),
        joints_to_msg(result, frame_id="world"),
        labelled_voxels_to_cloud(
            ellipsoid_voxels(result, grid), frame_id="world", field="ellipsoid"
        ),
    )


@pytest.fixture
def make_node(ros_context):
    from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode

    nodes = []

    def make(**overrides):
        params = [Parameter(n, value=v) for n, v in overrides.items()]
        node = LooseLimbedModelNode(context=ros_context, parameter_overrides=params)
        node.model_pub, node.marker_pub = Recorder(), Recorder()
        if node.settings.part_voxels:
            node.voxel_pub = Recorder()
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def test_markers_are_built_only_while_someone_listens(make_node) -> None:
    node = make_node()
    node.marker_pub.listeners = 0
    for k in range(2):
        ellipsoids, _, voxels = frame_msgs(FRAME + k * 100_000_000, k)
        node._on_voxels(voxels)
        node._on_ellipsoids(ellipsoids)
        node.marker_pub.listeners = 1
    assert len(node.model_pub.messages) == 2
    (markers,) = node.marker_pub.messages  # the second frame's, once a viewer listened
    assert markers.markers[0].header.stamp == node.model_pub.messages[1].header.stamp


def test_a_frame_comes_out_once_its_ellipsoids_and_voxels_are_in(make_node, capfd) -> None:
    node = make_node()
    ellipsoids, _, voxels = frame_msgs(FRAME, 0)
    node._on_voxels(voxels)
    assert node.model_pub.messages == []
    node._on_ellipsoids(ellipsoids)
    (model,) = node.model_pub.messages
    (parts,) = node.voxel_pub.messages
    assert parts.header.stamp == model.header.stamp == ellipsoids.header.stamp
    assert [f.name for f in parts.fields] == ["x", "y", "z", "part"]
    assert parts.width == voxels.width > 0
    # From the first frame the model publishes its parts, tentative, each with its ellipsoids.
    assert model.parts
    assert all(p.tentative for p in model.parts)
    explained = [e for p in model.parts for e in p.ellipsoid_ids]
    assert explained
    assert set(explained) <= {e.id for e in ellipsoids.ellipsoids}
    for t in range(1, 4):
        ellipsoids, _, voxels = frame_msgs((t + 1) * FRAME, t)
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    assert not any(p.tentative for p in node.model_pub.messages[-1].parts)
    assert len(node.model_pub.messages) == 4
    assert "parts confirmed: [" in capfd.readouterr().err


def test_a_malformed_voxel_cloud_costs_only_its_frame(make_node, capfd) -> None:
    node = make_node()
    for t in range(3):
        ellipsoids, _, voxels = frame_msgs((t + 1) * FRAME, t)
        if t == 1:
            voxels.fields[3].name = "label"  # not the decomposition's layout
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    assert len(node.model_pub.messages) == len(node.voxel_pub.messages) == 2  # it goes on
    ((cause, count),) = node.problems.counts.items()
    assert cause.startswith("frame:labelled voxels: fields")
    assert count == 1
    (line,) = warnings_about(capfd.readouterr().err, "skipped")
    assert "'ellipsoid' INT32" in line


def test_without_part_voxels_the_model_still_runs(make_node) -> None:
    node = make_node(part_voxels=False)
    ellipsoids, _, voxels = frame_msgs(FRAME, 0)
    node._on_ellipsoids(ellipsoids)
    node._on_voxels(voxels)
    assert len(node.model_pub.messages) == 1
    assert node.voxel_pub is None


def test_ellipsoids_whose_voxels_never_come_expire_said_once(make_node, capfd) -> None:
    node = make_node(pair_timeout_s=0.15)
    for t in range(4):
        ellipsoids, _, voxels = frame_msgs((t + 1) * FRAME, t)
        node._on_ellipsoids(ellipsoids)
        if t == 3:
            node._on_voxels(voxels)  # only the last frame's cloud arrives
    assert [m.header.stamp.nanosec for m in node.model_pub.messages] == [4 * FRAME]
    # Frames 1 and 2 expired unpaired (0.15 s): said once, counted twice.
    assert node.problems.counts == {"unpaired:labelled_voxels": 2}
    (line,) = warnings_about(capfd.readouterr().err, "no labelled_voxels for frame")
    assert "/labelled_voxels" in line


def test_a_frame_completed_after_a_later_one_restarts_the_model(make_node) -> None:
    # The decomposition sends each topic in order, so frames complete in order but after a
    # loop of the source: a frame older than the last one taken starts the model afresh.
    node = make_node()
    frames = [frame_msgs((t + 1) * FRAME, t) for t in range(2)]
    for ellipsoids, _, _ in frames:
        node._on_ellipsoids(ellipsoids)
    node._on_voxels(frames[1][2])
    node._on_voxels(frames[0][2])
    assert [m.header.stamp.nanosec for m in node.model_pub.messages] == [2 * FRAME, FRAME]
    assert node.stamps.newest_ns == FRAME


def test_a_negative_stamp_is_dropped_logged_once_and_survived(make_node, capfd) -> None:
    node = make_node()
    for _ in range(2):
        ellipsoids, _, voxels = frame_msgs(FRAME, 0)
        for msg in (ellipsoids, voxels):
            msg.header.stamp.sec = -5
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    assert node.model_pub.messages == []
    assert node.problems.counts == {
        "stamp-negative:ellipsoids": 2, "stamp-negative:labelled_voxels": 2,
    }  # fmt: skip
    lines = warnings_about(capfd.readouterr().err, "before 1970")
    assert len(lines) == 2
    assert "ellipsoids: header.stamp sec -5 nanosec 100000000 is before 1970" in lines[0]
    ellipsoids, _, voxels = frame_msgs(FRAME, 0)
    node._on_ellipsoids(ellipsoids)
    node._on_voxels(voxels)
    assert len(node.model_pub.messages) == len(node.voxel_pub.messages) == 1


def test_different_faults_of_one_error_class_are_each_logged(make_node, capfd) -> None:
    node = make_node()
    ellipsoids, _, voxels = frame_msgs(FRAME, 0)
    ellipsoids.ellipsoids[1].id = ellipsoids.ellipsoids[0].id  # two ellipsoids, one id
    node._on_ellipsoids(ellipsoids)
    node._on_voxels(voxels)
    ellipsoids, _, voxels = frame_msgs(2 * FRAME, 1)
    voxels.fields[3].name = "label"
    node._on_ellipsoids(ellipsoids)
    node._on_voxels(voxels)
    assert node.model_pub.messages == []
    assert len(node.problems.counts) == 2
    assert len(warnings_about(capfd.readouterr().err, "skipped")) == 2


def test_a_restart_forgets_the_unpaired_messages_of_the_pass_before(make_node) -> None:
    node = make_node(part_voxels=False)
    for t in range(30, 33):
        ellipsoids, _, voxels = frame_msgs(t * FRAME, 0)
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    late, _, _ = frame_msgs(33 * FRAME, 0)
    node._on_ellipsoids(late)  # its voxels never come before the loop
    for t in range(2, 4):  # the bag looped
        ellipsoids, _, voxels = frame_msgs(t * FRAME, 0)
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    assert node.stamps.newest_ns == 3 * FRAME
    assert list(node._ellipsoids) == list(node._voxels) == []


def test_a_frame_stamped_before_the_previous_one_restarts_the_model_at_once(make_node) -> None:
    # The decomposition passes frames on in order: one back (a bag loop of 0.63 s) is a restart.
    node = make_node(part_voxels=False)
    stamps = [t * FRAME for t in range(30, 40)] + [round((t + 0.7) * FRAME) for t in range(33, 36)]
    for stamp in stamps:
        ellipsoids, _, voxels = frame_msgs(stamp, 0)
        node._on_ellipsoids(ellipsoids)
        node._on_voxels(voxels)
    published = [
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in node.model_pub.messages
    ]
    assert published == stamps
    assert node.problems.counts == {}
    assert all(p.tentative for p in node.model_pub.messages[-3].parts)  # a fresh model
