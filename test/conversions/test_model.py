"""The Loose-Limbed model message: the connection covariance in ROS's convention."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vgd_ros.conversions.model import model_from_msg, model_to_msg
from vgd_ros.core.model.state import ConnectionState, ModelState

pytestmark = pytest.mark.ros


def test_a_connection_s_rotation_covariance_is_about_part_a_s_axes() -> None:
    # part_b is turned 90° about z in part_a's frame and wobbles about its own x axis only: in
    # part_a's axes (PoseWithCovariance's convention) that is a wobble about y.
    turn = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    covariance = np.diag([1e-4, 2e-4, 3e-4, 0.01, 0.0, 0.0])
    link = ConnectionState(
        part_a=1, part_b=2, joint_in_a=np.zeros(3), joint_in_b=np.zeros(3),
        joint_world=np.zeros(3), joint_residual=0.0, relative_rotation=turn,
        relative_translation=np.array([0.3, 0.0, 0.0]), relative_covariance=covariance,
        probability=0.9, observation_count=4, support=4,
    )  # fmt: skip
    state = ModelState(stamp_ns=1, frame_count=4, parts=(), connections=(link,), association=())
    (conn,) = model_to_msg(state, frame_id="world").connections
    published = np.reshape(conn.relative_pose.covariance, (6, 6))
    np.testing.assert_allclose(np.diag(published), [1e-4, 2e-4, 3e-4, 0.0, 0.01, 0.0], atol=1e-15)
    (back,) = model_from_msg(model_to_msg(state, frame_id="world")).connections
    np.testing.assert_allclose(back.relative_covariance, covariance, atol=1e-15)


@pytest.mark.parametrize(
    ("axes", "needle"),
    [
        ([[0.3, 0, 0], [0, 0.2, 0], [0, 0, -0.1]], "not a right-handed orthogonal frame"),
        ([[0.3, 0, 0], [0, 0.2, 0], [0, 0, 0.0]], "must be positive, longest first"),
        ([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.05]], "must be positive, longest first"),
        ([[0.3, 0, 0], [0.1, 0.2, 0], [0, 0, 0.05]], "not a right-handed orthogonal frame"),
    ],
    ids=["left-handed", "zero", "shortest-first", "skewed"],
)
def test_ellipsoid_axes_no_fit_gives_are_named(axes, needle) -> None:
    from vgd_ros.conversions.parts import ellipsoids_from_msg, ellipsoids_to_msg
    from vgd_ros.core.types import DecompositionResult, Ellipsoid, GridGeometry
    from vgd_ros.errors import MessageError

    good = Ellipsoid(0, np.zeros(3), np.diag([0.3, 0.2, 0.05]), 10, 0.1)
    result = DecompositionResult(
        stamp_ns=1, geometry=GridGeometry(np.zeros(3), 0.1, (2, 2, 2)), ellipsoids=(good,),
        joints=(), labels=np.full((2, 2, 2), -1, np.int32),
    )  # fmt: skip
    msg = ellipsoids_to_msg(result, frame_id="world")
    assert len(ellipsoids_from_msg(msg)[1]) == 1
    for field, row in zip(("axis_a", "axis_b", "axis_c"), axes):
        axis = getattr(msg.ellipsoids[0], field)
        axis.x, axis.y, axis.z = (float(v) for v in row)
    with pytest.raises(MessageError, match=rf"ellipsoids\[0\]: .*{needle}"):
        ellipsoids_from_msg(msg)


def test_a_thin_rod_s_equal_semi_axes_survive_the_message() -> None:
    # A one-voxel rod along a face diagonal: its two thin semi-axes are equal, and the fit's
    # unit directions give them lengths a last bit apart, in either order.
    from vgd_ros.conversions.parts import ellipsoids_from_msg, ellipsoids_to_msg
    from vgd_ros.core.decomposition.vgd import DecompositionParams, decompose
    from vgd_ros.core.types import GridGeometry, OccupancyGrid

    read = 0
    for direction in ((1, 1, 0), (1, 0, 1), (1, -1, 0)):
        probability = np.zeros((16, 16, 16), np.float32)
        for k in range(11):
            x, y, z = np.array([2, 7, 2]) + k * np.array(direction) + (0, 0, 0)
            probability[x % 16, y % 16, z % 16] = 1.0
        grid = OccupancyGrid(0, GridGeometry(np.zeros(3), 0.05, (16, 16, 16)), probability, 0.5)
        result = decompose(grid, DecompositionParams(min_voxels=5))
        read += len(ellipsoids_from_msg(ellipsoids_to_msg(result, frame_id="world"))[1])
    assert read >= 3


def test_a_part_s_tentative_flag_and_ellipsoids_survive_the_message() -> None:
    from vgd_ros.core.model.state import PartState

    def part(pid: int, tentative: bool, ellipsoids: tuple[int, ...]) -> PartState:
        return PartState(
            id=pid, group=0, semi_axes=np.array([0.2, 0.1, 0.05]), position=np.zeros(3),
            rotation=np.eye(3), covariance=np.eye(6) * 1e-4, velocity=np.zeros(3),
            observation_count=1, frames_missing=0, tentative=tentative, ellipsoid_ids=ellipsoids,
        )  # fmt: skip

    parts = (part(3, True, (0,)), part(5, False, (1, 4)), part(6, False, ()))
    state = ModelState(stamp_ns=1, frame_count=1, parts=parts, connections=(), association=())
    back = model_from_msg(model_to_msg(state, frame_id="world"))
    assert [(p.id, p.tentative, p.ellipsoid_ids) for p in back.parts] == [
        (3, True, (0,)), (5, False, (1, 4)), (6, False, ()),
    ]  # fmt: skip


def test_a_joint_or_ellipsoid_beyond_a_thousand_kilometres_is_named() -> None:
    # inf and 1e300 reached the model's norms and fits (overflow) before being refused.
    from vgd_ros.conversions.parts import (
        ellipsoids_from_msg,
        ellipsoids_to_msg,
        joints_from_msg,
        joints_to_msg,
    )
    from vgd_ros.core.types import DecompositionResult, Ellipsoid, GridGeometry, Joint
    from vgd_ros.errors import MessageError

    ellipsoid = Ellipsoid(0, np.zeros(3), np.diag([0.3, 0.2, 0.05]), 10, 0.1)
    joint = Joint(0, 0, 1, np.zeros(3), np.ones(3), -np.ones(3), 4)
    result = DecompositionResult(
        stamp_ns=1, geometry=GridGeometry(np.zeros(3), 0.1, (2, 2, 2)), ellipsoids=(ellipsoid,),
        joints=(joint,), labels=np.full((2, 2, 2), -1, np.int32),
    )  # fmt: skip
    ellipsoids = ellipsoids_to_msg(result, frame_id="w")
    joints = joints_to_msg(result, frame_id="w")
    ellipsoids.ellipsoids[0].axis_a.x = 1e300
    joints.joints[0].position.y = np.inf
    with pytest.raises(MessageError, match=r"ellipsoids\[0\]\.axis_a/b/c .* beyond 1e\+06 m"):
        ellipsoids_from_msg(ellipsoids)
    with pytest.raises(MessageError, match=r"joints\[0\]\.position \[0\.0, inf, 0\.0\] is not"):
        joints_from_msg(joints)
