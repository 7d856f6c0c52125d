"""The large messages (camera images, silhouette sets, occupancy grids) read from and written to
their serialized CDR bytes without rclpy's conversion of the big arrays.

rclpy's ``deserialize_message`` turns an image's or a grid's data into an ``array.array`` by way
of an intermediate copy (0.1-0.2 ms for a 640×480 bgr8 image, 2.6 ms for a 128³ grid, where a
memory copy takes 0.03 and 1 ms; 3.8 ms for a set of 8 mono8 silhouettes), and
``serialize_message`` is slower still (20 ms for a 128³ grid, 5.5 ms for the set). Here the
small fields are read from the bytes, and the arrays become read-only numpy views of them: a
node subscribes with ``raw=True`` and gets the message object the rest of its code reads. Grids
and silhouette sets are written as the bytes ``serialize_message`` would give (rclpy's
``publish`` takes them), with the alignment padding zeroed, which is also the canonical form a
bag holds.

Only little-endian plain CDR (encapsulation ``CDR_LE``, what rmw_fastrtps sends) is read this
way; any other encapsulation goes through ``deserialize_message``.
"""

from __future__ import annotations

import struct

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D

from vgd_ros.conversions.camera import silhouette_images
from vgd_ros.core.types import OccupancyGrid, Silhouettes
from vgd_ros.errors import MessageError

__all__ = [
    "image_from_cdr",
    "occupancy_from_cdr",
    "occupancy_to_cdr",
    "silhouettes_from_cdr",
    "silhouettes_to_cdr",
]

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
        self.time(header.stamp)
        header.frame_id = self.string()

    def time(self, stamp) -> None:
        stamp.sec = self.int32()
        stamp.nanosec = self.uint32()

    def image(self) -> Image:
        msg = Image()
        self.header(msg.header)
        msg.height = self.uint32()
        msg.width = self.uint32()
        msg.encoding = self.string()
        msg.is_bigendian = self.uint8()
        msg.step = self.uint32()
        # The generated setter would copy the view into an array.array: set the field's slot.
        msg._data = self.array(np.dtype(np.uint8))
        return msg


class _Writer:
    """Builds CDR bytes field by field, the padding zeroed; the arrays are copied once, when
    the parts are joined."""

    def __init__(self) -> None:
        self.parts: list = [_CDR_LE]
        self.size = 0  # bytes after the encapsulation header

    def _put(self, fmt: str, alignment: int, *values) -> None:
        pad = -self.size % alignment
        if pad:
            self.parts.append(bytes(pad))
        packed = struct.pack(fmt, *values)
        self.parts.append(packed)
        self.size += pad + len(packed)

    def uint32(self, value: int) -> None:
        self._put("<I", 4, value)

    def uint8(self, value: int) -> None:
        self._put("<B", 1, value)

    def string(self, value: str) -> None:
        raw = value.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self.parts.append(raw)
        self.size += len(raw)

    def time(self, stamp_ns: int) -> None:
        if stamp_ns < 0:
            raise MessageError(f"stamp must be >= 0 ns, got {stamp_ns!r}")
        self._put("<iI", 4, *divmod(int(stamp_ns), 1_000_000_000))

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.time(stamp_ns)
        self.string(frame_id)

    def bytes_array(self, data: np.ndarray) -> None:
        """A uint8[] of a C-contiguous array's bytes."""
        self.uint32(data.nbytes)
        self.parts.append(data.data if data.flags.c_contiguous else data.tobytes())
        self.size += data.nbytes

    def result(self) -> bytes:
        return b"".join(self.parts)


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
    return _Reader(data, "image").image()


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


def silhouettes_from_cdr(data: bytes) -> MultiViewSilhouettes:
    """The ``vgd_msgs/MultiViewSilhouettes`` of serialized bytes; each image's ``data`` is a
    read-only uint8 view of ``data`` (which they keep alive).

    Raises:
        MessageError: bytes that hold no set (as for :func:`image_from_cdr`).
    """
    if data[:4] != _CDR_LE:
        return _deserialized(data, MultiViewSilhouettes, "silhouettes")
    reader = _Reader(data, "silhouettes")
    msg = MultiViewSilhouettes()
    reader.header(msg.header)
    msg.camera_names = [reader.string() for _ in range(reader.uint32())]
    stamps = []
    for _ in range(reader.uint32()):
        stamps.append(Time())
        reader.time(stamps[-1])
    msg.source_stamps = stamps
    msg.silhouettes = [reader.image() for _ in range(reader.uint32())]
    return msg


def silhouettes_to_cdr(silhouettes: Silhouettes, *, frame_id: str) -> bytes:
    """The serialized ``vgd_msgs/MultiViewSilhouettes`` of a set, byte for byte what
    :func:`~vgd_ros.conversions.camera.silhouettes_to_msg` and ``serialize_message`` give,
    padding zeroed; one copy of the images.

    Raises:
        MessageError: as for ``silhouettes_to_msg``.
    """
    images = silhouette_images(silhouettes)
    out = _Writer()
    out.header(silhouettes.stamp_ns, frame_id)
    out.uint32(len(silhouettes.names))
    for name in silhouettes.names:
        out.string(name)
    out.uint32(len(silhouettes.source_stamps_ns))
    for stamp in silhouettes.source_stamps_ns:
        out.time(stamp)
    out.uint32(len(images))
    for image, stamp, optical in zip(
        images, silhouettes.source_stamps_ns, silhouettes.frame_ids, strict=True
    ):
        image = np.ascontiguousarray(image)
        out.header(stamp, optical)
        out.uint32(image.shape[0])  # height
        out.uint32(image.shape[1])  # width
        out.string("mono8")
        out.uint8(0)  # is_bigendian
        out.uint32(image.shape[1])  # step
        out.bytes_array(image)
    return out.result()
