"""Labelled voxel clouds: the round trip, and malformed clouds named."""

from __future__ import annotations

import re

import numpy as np
import pytest

from vgd_ros.conversions.grid import labelled_voxels_from_cloud, labelled_voxels_to_cloud
from vgd_ros.core.types import LabelledVoxels
from vgd_ros.errors import MessageError

pytestmark = pytest.mark.ros


def voxels() -> LabelledVoxels:
    points = np.array([[0.1, 0.2, 0.3], [-1.0, 2.5, 0.03125]]).astype(np.float32)
    return LabelledVoxels(1_700_000_000_123_456_789, points.astype(float), np.array([4, -1]), 0.03)


def test_labelled_voxels_survive_the_round_trip() -> None:
    msg = labelled_voxels_to_cloud(voxels(), frame_id="world", field="part")
    assert [f.name for f in msg.fields] == ["x", "y", "z", "part"]
    assert (msg.header.frame_id, msg.width, msg.point_step) == ("world", 2, 16)
    back = labelled_voxels_from_cloud(msg, field="part", voxel_size=0.03)
    np.testing.assert_array_equal(back.points, voxels().points)
    np.testing.assert_array_equal(back.labels, [4, -1])
    assert (back.stamp_ns, back.voxel_size) == (voxels().stamp_ns, 0.03)


def test_another_layout_or_a_short_buffer_is_named() -> None:
    msg = labelled_voxels_to_cloud(voxels(), frame_id="world", field="part")
    with pytest.raises(MessageError, match="'ellipsoid' INT32"):
        labelled_voxels_from_cloud(msg, field="ellipsoid", voxel_size=0.03)
    msg.data = msg.data[:-4]
    with pytest.raises(MessageError, match="data has 28 bytes"):
        labelled_voxels_from_cloud(msg, field="part", voxel_size=0.03)


def test_a_field_count_padded_rows_or_a_nan_point_are_named() -> None:
    msg = labelled_voxels_to_cloud(voxels(), frame_id="world", field="part")
    msg.fields[3].count = 0
    with pytest.raises(MessageError, match="'part' INT32"):
        labelled_voxels_from_cloud(msg, field="part", voxel_size=0.03)
    msg = labelled_voxels_to_cloud(voxels(), frame_id="world", field="part")
    msg.height, msg.width, msg.row_step = 2, 1, 999
    with pytest.raises(MessageError, match="row_step 999 is not width × point_step"):
        labelled_voxels_from_cloud(msg, field="part", voxel_size=0.03)
    nan = LabelledVoxels(0, np.array([[np.nan, 0.0, 0.0]]), np.array([1]), 0.03)
    msg = labelled_voxels_to_cloud(nan, frame_id="world", field="part")
    with pytest.raises(MessageError, match="a point is not finite"):
        labelled_voxels_from_cloud(msg, field="part", voxel_size=0.03)


@pytest.mark.parametrize("value", [np.nan, 1.5, -0.25])
def test_a_probability_outside_0_1_is_named(value) -> None:
    from vgd_ros.conversions.grid import occupancy_from_msg, occupancy_to_msg
    from vgd_ros.core.types import GridGeometry, OccupancyGrid

    probability = np.full((2, 3, 4), 0.5, np.float32)
    probability[1, 2, 3] = value
    grid = OccupancyGrid(0, GridGeometry(np.zeros(3), 0.1, (2, 3, 4)), probability, 0.5)
    msg = occupancy_to_msg(grid, frame_id="world")
    with pytest.raises(MessageError, match=rf"probability {value!r} is not in \[0, 1\]"):
        occupancy_from_msg(msg)


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("resolution", 1e-300, "resolution 1e-300 m is not in [1e-06, 1000] m"),
        ("resolution", 1e160, "resolution 1e+160 m is not in"),
        ("origin", 1e300, "origin [1e+300, 0.0, 0.0] is not finite or beyond"),
        ("origin", 999_999.99, "far corner"),
    ],
)
def test_a_grid_whose_geometry_would_overflow_is_refused_naming_the_field(field, value, needle):
    from vgd_ros.conversions.grid import occupancy_from_msg, occupancy_to_msg
    from vgd_ros.core.types import GridGeometry, OccupancyGrid

    geometry = GridGeometry(origin=np.zeros(3), resolution=0.02, shape=(4, 3, 2))
    msg = occupancy_to_msg(
        OccupancyGrid(0, geometry, np.zeros((4, 3, 2), np.float32), 0.5), frame_id="world"
    )
    if field == "origin":
        msg.origin.x = value
    else:
        msg.resolution = value
    with pytest.raises(MessageError, match=re.escape(needle)):
        occupancy_from_msg(msg)
