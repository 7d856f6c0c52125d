"""The large messages (camera images, occupancy grids) read from and written to their serialized
CDR bytes without rclpy's conversion of the big array.

rclpy's ``deserialize_message`` turns an image's or a grid's data into an ``array.array`` by way
of an intermediate copy (0.18 ms for a 640×480 bgr8 image, 5.7 ms for a 128³ grid, where a
memory copy takes 0.03 and 1 ms), and ``serialize_message`` copies a grid twice more. Here the
small fields are read from the bytes, and the array becomes a read-only numpy view of them: a
node subscribes with ``raw=True`` and gets the message object the rest of its code reads. A grid
is written as the bytes ``serialize_message`` would give (rclpy's ``publish`` takes them), with
the alignment padding zeroed, which is also the canonical form a bag holds.

Only little-endian plain CDR (encapsulation ``CDR_LE``, what rmw_fastrtps sends) is read this
way; any other encapsulation goes through ``deserialize_message``.
"""

from __future__ import annotations

import struct

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from vgd_msgs.msg import OccupancyGrid3D

from vgd_ros.core.types import OccupancyGrid
from vgd_ros.errors import MessageError

__all__ = ["image_from_cdr", "occupancy_from_cdr", "occupancy_to_cdr"]

#: The encapsulation header of little-endian plain CDR (XCDR1), options zero.
_CDR_LE = b"\x00\x01\x00\x00"


class _Reader:
    """Reads CDR primitives in order; offsets and alignment count from after the encapsulation
    header, as CDR does."""

    def __init__(self, data: bytes, what: str) -> None:
        self.data = data
        self.what = what
        self.at = len(_CDR_LE)

    def _take(self, fmt: str, size: int) -> tuple:
        self.at += -(self.at - len(_CDR_LE)) % size
        end = self.at + struct.calcsize(fmt)
        if end > len(self.data):
            raise MessageError(f"{self.what}: serialized message truncated at byte {self.at}")
        values = struct.unpack_from(fmt, self.data, self.at)
        self.at = end
        return values

    def uint32(self) -> int:
        return self._take("<I", 4)[0]

    def int32(self) -> int:
        return self._take("<i", 4)[0]

    def float32(self) -> float:
        return self._take("<f", 4)[0]

    def float64(self) -> float:
        return self._take("<d", 8)[0]

    def uint8(self) -> int:
        return self._take("<B", 1)[0]

    def string(self) -> str:
        length = self.uint32()  # with its terminating NUL
        raw = self._take(f"<{length}s", 1)[0] if length else b""
        return raw[:-1].decode("utf-8", errors="replace")

    def array(self, dtype: np.dtype) -> np.ndarray:
        """A sequence of primitives as a read-only view of the bytes."""
        count = self.uint32()
        self.at += -(self.at - len(_CDR_LE)) % dtype.itemsize
        end = self.at + count * dtype.itemsize
        if end > len(self.data):
            raise MessageError(
                f"{self.what}: serialized message holds {len(self.data) - self.at} bytes for "
                f"{count} values of {dtype.itemsize} bytes"
            )
        view = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.at)
        self.at = end
        return view

    def header(self, header) -> None:
        header.stamp.sec = self.int32()
        header.stamp.nanosec = self.uint32()
        header.frame_id = self.string()


def _deserialized(data: bytes, msg_type: type, what: str):
    try:
        return deserialize_message(data, msg_type)
    except Exception as err:  # rclpy raises bare RuntimeErrors for bytes it cannot read
        raise MessageError(f"{what}: serialized message cannot be deserialized: {err}") from None


def image_from_cdr(data: bytes) -> Image:
    """The ``sensor_msgs/Image`` of serialized bytes; its ``data`` is a read-only uint8 view of
    ``data`` (which it keeps alive).

    Raises:
        MessageError: bytes that hold no image (truncated, another encapsulation that rclpy
            cannot read either).
    """
    if data[:4] != _CDR_LE:
        return _deserialized(data, Image, "image")
    reader = _Reader(data, "image")
    msg = Image()
    reader.header(msg.header)
    msg.height = reader.uint32()
    msg.width = reader.uint32()
    msg.encoding = reader.string()
    msg.is_bigendian = reader.uint8()
    msg.step = reader.uint32()
    # The generated setter would copy the view into an array.array: set the field's slot.
    msg._data = reader.array(np.dtype(np.uint8))
    return msg


def occupancy_from_cdr(data: bytes) -> OccupancyGrid3D:
    """The ``vgd_msgs/OccupancyGrid3D`` of serialized bytes; its ``probability`` is a read-only
    float32 view of ``data`` (which it keeps alive).

    Raises:
        MessageError: bytes that hold no grid (as for :func:`image_from_cdr`).
    """
    if data[:4] != _CDR_LE:
        return _deserialized(data, OccupancyGrid3D, "occupancy")
    reader = _Reader(data, "occupancy")
    msg = OccupancyGrid3D()
    reader.header(msg.header)
    msg.origin.x, msg.origin.y, msg.origin.z = (reader.float64() for _ in range(3))
    msg.resolution = reader.float64()
    msg.size_x, msg.size_y, msg.size_z = (reader.uint32() for _ in range(3))
    msg.threshold = reader.float32()
    msg._probability = reader.array(np.dtype("<f4"))
    return msg


def occupancy_to_cdr(grid: OccupancyGrid, *, frame_id: str) -> bytes:
    """The serialized ``vgd_msgs/OccupancyGrid3D`` of a grid, byte for byte what
    :func:`~vgd_ros.conversions.grid.occupancy_to_msg` and ``serialize_message`` give, padding
    zeroed; one copy of the probabilities.

    Raises:
        MessageError: a stamp before 1970.
    """
    if grid.stamp_ns < 0:
        raise MessageError(f"stamp must be >= 0 ns, got {grid.stamp_ns!r}")
    sec, nanosec = divmod(int(grid.stamp_ns), 1_000_000_000)
    name = frame_id.encode("utf-8") + b"\x00"
    geometry = grid.geometry
    flat = np.asarray(grid.probability, dtype="<f4").ravel(order="F")  # a view when x fastest
    header = struct.pack("<iII", sec, nanosec, len(name)) + name
    return b"".join(
        [
            _CDR_LE,
            header,
            bytes(-len(header) % 8),  # the origin's float64 are 8-aligned
            struct.pack("<4d", *(float(v) for v in geometry.origin), float(geometry.resolution)),
            # Sizes, threshold and the sequence's length: 4-aligned as the float32 after them.
            struct.pack("<3IfI", *(int(n) for n in geometry.shape), grid.threshold, flat.size),
            flat.data,
        ]
    )
