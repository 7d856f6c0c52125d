"""Images and grids read from and written to their serialized bytes: the messages rclpy's
(de)serialization gives, with the big arrays as views."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D

from vgd_ros.conversions.camera import (
    array_to_image,
    image_to_array,
    silhouettes_from_msg,
    silhouettes_to_msg,
)
from vgd_ros.conversions.cdr import (
    image_from_cdr,
    occupancy_from_cdr,
    occupancy_to_cdr,
    silhouettes_from_cdr,
    silhouettes_to_cdr,
)
from vgd_ros.conversions.grid import occupancy_from_msg, occupancy_to_msg
from vgd_ros.core.types import GridGeometry, OccupancyGrid, Silhouettes
from vgd_ros.errors import MessageError
from vgd_ros.io.typestore import vgd_typestore

GRID_TYPE = "vgd_msgs/msg/OccupancyGrid3D"
# Every length of a frame id modulo 8: the padding before the next 8-aligned field varies.
FRAME_IDS = ["", "w", "ab", "abc", "wrld", "world", "map_00", "optical", "cam00_op", "a" * 13]


def _grid(shape=(5, 6, 7), stamp_ns=1_700_000_000_123_456_789) -> OccupancyGrid:
    rng = np.random.default_rng(2)
    probability = np.asfortranarray(rng.random(shape).astype(np.float32))
    geometry = GridGeometry(np.array([0.1, -2.0, 3.5]), 0.02, shape)
    return OccupancyGrid(stamp_ns, geometry, probability, 0.45)


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_a_grid_is_written_as_the_canonical_serialization(frame_id: str) -> None:
    grid = _grid()
    written = occupancy_to_cdr(grid, frame_id=frame_id)
    msg = occupancy_to_msg(grid, frame_id=frame_id)
    store = vgd_typestore()
    # rclpy leaves the padding uninitialized; the typestore's round trip zeroes it, as a bag
    # writer stores it.
    canonical = store.serialize_cdr(
        store.deserialize_cdr(serialize_message(msg), GRID_TYPE), GRID_TYPE
    )
    assert written == bytes(canonical)
    # Through the bytes both sides: float32 fields read back rounded.
    received = deserialize_message(serialize_message(msg), OccupancyGrid3D)
    assert deserialize_message(written, OccupancyGrid3D) == received


def test_a_grid_not_ordered_x_fastest_is_written_x_fastest() -> None:
    grid = _grid()
    c_ordered = OccupancyGrid(
        grid.stamp_ns, grid.geometry, np.ascontiguousarray(grid.probability), grid.threshold
    )
    assert occupancy_to_cdr(c_ordered, frame_id="w") == occupancy_to_cdr(grid, frame_id="w")


@pytest.mark.parametrize("frame_id", FRAME_IDS)
def test_a_grid_read_from_its_bytes_is_the_deserialized_one(frame_id: str) -> None:
    msg = occupancy_to_msg(_grid(), frame_id=frame_id)
    data = serialize_message(msg)
    read = occupancy_from_cdr(data)
    received = deserialize_message(data, OccupancyGrid3D)
    assert read.header == msg.header
    for field in ("origin", "resolution", "size_x", "size_y", "size_z", "threshold"):
        assert getattr(read, field) == getattr(received, field)
    assert isinstance(read.probability, np.ndarray)
    assert not read.probability.flags.writeable  # a view of the bytes, not a copy
    got, want = occupancy_from_msg(read), occupancy_from_msg(msg)
    np.testing.assert_array_equal(got.probability, want.probability)
    assert got.stamp_ns == want.stamp_ns


def test_a_truncated_grid_is_one_message_error() -> None:
    data = occupancy_to_cdr(_grid(), frame_id="world")
    with pytest.raises(MessageError, match="occupancy: serialized message holds"):
        occupancy_from_cdr(data[:-3])
    with pytest.raises(MessageError, match="occupancy: serialized message truncated"):
        occupancy_from_cdr(data[:20])


def test_a_big_endian_grid_is_deserialized_by_rclpy() -> None:
    msg = occupancy_to_msg(_grid(), frame_id="world")
    store = vgd_typestore()
    big = store.serialize_cdr(
        store.deserialize_cdr(serialize_message(msg), GRID_TYPE), GRID_TYPE, little_endian=False
    )
    assert bytes(big[:2]) == b"\x00\x00"  # CDR_BE
    assert occupancy_from_cdr(bytes(big)) == deserialize_message(
        serialize_message(msg), OccupancyGrid3D
    )


@pytest.mark.parametrize("frame_id", FRAME_IDS)
@pytest.mark.parametrize(
    ("encoding", "shape", "dtype"),
    [("bgr8", (6, 5, 3), np.uint8), ("mono8", (6, 7), np.uint8), ("32FC1", (3, 4), np.float32)],
)
def test_an_image_read_from_its_bytes_is_the_deserialized_one(frame_id, encoding, shape, dtype):
    rng = np.random.default_rng(5)
    pixels = (rng.random(shape) * 250).astype(dtype)
    msg = array_to_image(pixels, encoding=encoding, stamp_ns=12_000_000_345, frame_id=frame_id)
    read = image_from_cdr(serialize_message(msg))
    for field in ("header", "height", "width", "encoding", "is_bigendian", "step"):
        assert getattr(read, field) == getattr(msg, field)
    assert not read.data.flags.writeable
    np.testing.assert_array_equal(image_to_array(read), pixels)


def test_an_image_with_padded_rows_is_read_without_its_padding() -> None:
    msg = Image(height=2, width=3, encoding="mono8", step=4)
    msg.data = bytes([1, 2, 3, 99, 4, 5, 6, 99])
    read = image_from_cdr(serialize_message(msg))
    np.testing.assert_array_equal(image_to_array(read), [[1, 2, 3], [4, 5, 6]])


def test_a_truncated_image_is_one_message_error() -> None:
    msg = array_to_image(np.zeros((4, 4), np.uint8), encoding="mono8", stamp_ns=0, frame_id="c")
    with pytest.raises(MessageError, match="image: serialized message holds"):
        image_from_cdr(serialize_message(msg)[:-1])


def test_bytes_rclpy_cannot_read_either_are_one_message_error() -> None:
    garbage = b"\x00\x00\x00\x00" + b"\xff" * 7  # CDR_BE, then a length past the end
    with pytest.raises(MessageError, match="image: serialized message cannot be deserialized"):
        image_from_cdr(garbage)
    with pytest.raises(MessageError, match="occupancy: serialized message cannot be"):
        occupancy_from_cdr(garbage)


def _set(k: int) -> Silhouettes:
    """Three cameras whose names and frames are k characters longer (alignment varies), one
    image of odd width, one float image (converted to levels)."""
    rng = np.random.default_rng(k)
    images = (
        rng.integers(0, 256, (5, 7), dtype=np.uint8),
        rng.integers(0, 256, (4, 4), dtype=np.uint8),
        rng.random((3, 5)).astype(np.float32),
    )
    return Silhouettes(
        stamp_ns=1_700_000_000_000_000_000 + k,
        names=tuple(f"cam{i}" + "x" * k for i in range(3)),
        probabilities=images,
        source_stamps_ns=tuple(1_700_000_000_000_000_000 - 1000 * i for i in range(3)),
        frame_ids=tuple(f"cam{i}_optical" + "y" * k for i in range(3)),
    )


@pytest.mark.parametrize("k", range(4))
def test_a_silhouette_set_is_written_as_the_canonical_serialization(k: int) -> None:
    silhouettes = _set(k)
    msg = silhouettes_to_msg(silhouettes, frame_id="w" * k)
    store = vgd_typestore()
    kind = "vgd_msgs/msg/MultiViewSilhouettes"
    canonical = store.serialize_cdr(store.deserialize_cdr(serialize_message(msg), kind), kind)
    assert silhouettes_to_cdr(silhouettes, frame_id="w" * k) == bytes(canonical)


@pytest.mark.parametrize("k", range(4))
def test_a_silhouette_set_read_from_its_bytes_is_the_deserialized_one(k: int) -> None:
    data = serialize_message(silhouettes_to_msg(_set(k), frame_id="w" * k))
    read = silhouettes_from_cdr(data)
    received = deserialize_message(data, MultiViewSilhouettes)
    assert read.header == received.header
    assert read.camera_names == received.camera_names
    assert read.source_stamps == received.source_stamps
    got = silhouettes_from_msg(read, levels=True)
    want = silhouettes_from_msg(received, levels=True)
    assert (got.names, got.source_stamps_ns, got.frame_ids) == (
        want.names, want.source_stamps_ns, want.frame_ids
    )  # fmt: skip
    for a, b in zip(got.probabilities, want.probabilities, strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(MessageError, match="silhouettes: serialized message holds"):
        silhouettes_from_cdr(data[:-1])
