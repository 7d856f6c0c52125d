"""The ``loose_limbed_model`` node in-process: ellipsoids, joints and labelled voxels paired by
stamp; a malformed voxel cloud costs only that frame's part voxels."""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import Recorder, warnings_about
from rclpy.parameter import Parameter

from vgd_ros.core.types import GridGeometry, OccupancyGrid

pytestmark = pytest.mark.ros

FRAME = 100_000_000


def frame_msgs(stamp_ns: int, shift: int):
    """The decomposition's three messages of two balls moved ``shift`` voxels along x."""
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


def test_a_frame_comes_out_once_its_three_messages_are_in(make_node) -> None:
    node = make_node()
    ellipsoids, joints, voxels = frame_msgs(FRAME, 0)
    node._on_voxels(voxels)
    node._on_ellipsoids(ellipsoids)
    assert node.model_pub.messages == []
    node._on_joints(joints)
    (model,) = node.model_pub.messages
    (parts,) = node.voxel_pub.messages
    assert parts.header.stamp == model.header.stamp == ellipsoids.header.stamp
    assert [f.name for f in parts.fields] == ["x", "y", "z", "part"]
    assert parts.width == voxels.width > 0


def test_a_malformed_voxel_cloud_costs_only_its_part_voxels(make_node, capfd) -> None:
    node = make_node()
    for t in range(3):
        ellipsoids, joints, voxels = frame_msgs((t + 1) * FRAME, t)
        if t > 0:
            voxels.fields[3].name = "label"  # not the decomposition's layout
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
        node._on_voxels(voxels)
    assert len(node.model_pub.messages) == 3  # the model goes on
    assert len(node.voxel_pub.messages) == 1
    ((cause, count),) = node.problems.counts.items()
    assert cause.startswith("voxels:labelled voxels: fields")
    assert count == 2
    (line,) = warnings_about(capfd.readouterr().err, "labelled_voxels of frame")
    assert "'ellipsoid' INT32" in line


def test_without_part_voxels_the_model_runs_on_ellipsoids_and_joints(make_node) -> None:
    node = make_node(part_voxels=False)
    ellipsoids, joints, _ = frame_msgs(FRAME, 0)
    node._on_ellipsoids(ellipsoids)
    node._on_joints(joints)
    assert len(node.model_pub.messages) == 1
    assert node.voxel_pub is None


def test_the_model_does_not_wait_for_voxels_that_never_come(make_node, capfd) -> None:
    node = make_node(pair_timeout_s=0.15)
    for t in range(4):
        ellipsoids, joints, voxels = frame_msgs((t + 1) * FRAME, t)
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
        if t == 3:
            node._on_voxels(voxels)  # only the last frame's cloud arrives
    assert len(node.model_pub.messages) == 4
    assert [m.header.stamp.nanosec for m in node.voxel_pub.messages] == [4 * FRAME]
    # Frames 1 and 2 expired unpaired (0.15 s): said once, counted twice.
    assert node.problems.counts == {"voxels:missing": 2}
    (line,) = warnings_about(capfd.readouterr().err, "no labelled_voxels for frame")
    assert "/labelled_voxels" in line


def test_voxels_of_an_earlier_frame_after_a_later_one_are_skipped(make_node) -> None:
    node = make_node()
    frames = [frame_msgs((t + 1) * FRAME, t) for t in range(2)]
    for ellipsoids, joints, _ in frames:
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
    node._on_voxels(frames[1][2])
    node._on_voxels(frames[0][2])
    assert [m.header.stamp.nanosec for m in node.voxel_pub.messages] == [2 * FRAME]
    assert node.problems.counts == {"voxels:late": 1}


def test_a_negative_stamp_is_dropped_logged_once_and_survived(make_node, capfd) -> None:
    node = make_node()
    for _ in range(2):
        ellipsoids, joints, voxels = frame_msgs(FRAME, 0)
        for msg in (ellipsoids, joints, voxels):
            msg.header.stamp.sec = -5
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
        node._on_voxels(voxels)
    assert node.model_pub.messages == []
    assert node.problems.counts == {
        "stamp-negative:ellipsoids": 2, "stamp-negative:joints": 2,
        "stamp-negative:labelled_voxels": 2,
    }  # fmt: skip
    lines = warnings_about(capfd.readouterr().err, "before 1970")
    assert len(lines) == 3
    assert "ellipsoids: header.stamp sec -5 nanosec 100000000 is before 1970" in lines[0]
    ellipsoids, joints, voxels = frame_msgs(FRAME, 0)
    node._on_ellipsoids(ellipsoids)
    node._on_joints(joints)
    node._on_voxels(voxels)
    assert len(node.model_pub.messages) == len(node.voxel_pub.messages) == 1


def test_different_faults_of_one_error_class_are_each_logged(make_node, capfd) -> None:
    node = make_node()
    ellipsoids, joints, _ = frame_msgs(FRAME, 0)
    ellipsoids.ellipsoids[1].id = ellipsoids.ellipsoids[0].id  # two ellipsoids, one id
    node._on_ellipsoids(ellipsoids)
    node._on_joints(joints)
    ellipsoids, joints, _ = frame_msgs(2 * FRAME, 1)
    joints.joints[0].ellipsoid_b = 99  # a joint naming no ellipsoid of the frame
    node._on_ellipsoids(ellipsoids)
    node._on_joints(joints)
    assert node.model_pub.messages == []
    assert len(node.problems.counts) == 2
    assert len(warnings_about(capfd.readouterr().err, "skipped")) == 2


def test_a_restart_forgets_the_unpaired_messages_of_the_pass_before(make_node) -> None:
    node = make_node(part_voxels=False)
    for t in range(30, 33):
        ellipsoids, joints, _ = frame_msgs(t * FRAME, 0)
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
    late, _, _ = frame_msgs(33 * FRAME, 0)
    node._on_ellipsoids(late)  # its joints never come before the loop
    for t in range(2, 4):  # the bag looped
        ellipsoids, joints, _ = frame_msgs(t * FRAME, 0)
        node._on_ellipsoids(ellipsoids)
        node._on_joints(joints)
    assert node.stamps.newest_ns == 3 * FRAME
    assert list(node._ellipsoids) == list(node._joints) == []
