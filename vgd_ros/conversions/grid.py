"""Occupancy grids and voxel point clouds: rclpy messages ↔ core types."""

from __future__ import annotations

import array
import math

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from vgd_msgs.msg import OccupancyGrid3D

from vgd_ros.conversions.camera import ns_to_time, time_to_ns
from vgd_ros.core.motion_labels import LabelledVoxels
from vgd_ros.core.types import GridGeometry, OccupancyGrid
from vgd_ros.errors import MessageError

__all__ = [
    "labelled_voxels_from_cloud",
    "labelled_voxels_to_cloud",
    "occupancy_from_msg",
    "occupancy_to_cloud",
    "occupancy_to_msg",
]


def occupancy_to_msg(grid: OccupancyGrid, *, frame_id: str) -> OccupancyGrid3D:
    """The message of a grid; probabilities flattened with x fastest (see the .msg)."""
    geometry = grid.geometry
    msg = OccupancyGrid3D()
    msg.header.stamp = ns_to_time(grid.stamp_ns)
    msg.header.frame_id = frame_id
    msg.origin.x, msg.origin.y, msg.origin.z = (float(v) for v in geometry.origin)
    msg.resolution = float(geometry.resolution)
    msg.size_x, msg.size_y, msg.size_z = (int(n) for n in geometry.shape)
    msg.threshold = float(grid.threshold)
    flat = np.asarray(grid.probability, dtype=np.float32).ravel(order="F")
    # array.array from bytes is ~50x faster than assigning the numpy array to the field.
    msg.probability = array.array("f", flat.tobytes())
    return msg


def occupancy_from_msg(msg: OccupancyGrid3D) -> OccupancyGrid:
    """The grid of a message.

    Raises:
        MessageError: a size that does not match the number of values, a resolution that is not
            a positive finite number, a non-finite origin, or a threshold outside [0, 1].
    """
    shape = (int(msg.size_x), int(msg.size_y), int(msg.size_z))
    n = shape[0] * shape[1] * shape[2]
    if len(msg.probability) != n:
        raise MessageError(
            f"occupancy: probability has {len(msg.probability)} values, size_x × size_y × "
            f"size_z = {shape[0]} × {shape[1]} × {shape[2]} = {n}"
        )
    if not (math.isfinite(msg.resolution) and msg.resolution > 0):
        raise MessageError(f"occupancy: resolution {msg.resolution!r} is not a positive number")
    origin = np.array([msg.origin.x, msg.origin.y, msg.origin.z])
    if not np.all(np.isfinite(origin)):
        raise MessageError(f"occupancy: origin {origin.tolist()} is not finite")
    if not 0.0 <= msg.threshold <= 1.0:
        raise MessageError(f"occupancy: threshold {msg.threshold!r} is not in [0, 1]")
    flat = np.frombuffer(msg.probability, dtype=np.float32) if n else np.zeros(0, np.float32)
    return OccupancyGrid(
        stamp_ns=time_to_ns(msg.header.stamp),
        geometry=GridGeometry(origin=origin, resolution=float(msg.resolution), shape=shape),
        probability=flat.reshape(shape, order="F"),
        threshold=float(msg.threshold),
    )


def occupancy_to_cloud(grid: OccupancyGrid, *, frame_id: str) -> PointCloud2:
    """Centres of the occupied voxels as a PointCloud2 (x, y, z, occupancy: FLOAT32 at 0/4/8/12).

    Points are in the order of the grid's memory (x fastest), so the cloud is deterministic.
    """
    mask = grid.occupied.ravel(order="F")
    flat_index = np.flatnonzero(mask)
    shape = grid.geometry.shape
    ix = flat_index % shape[0]
    iy = (flat_index // shape[0]) % shape[1]
    iz = flat_index // (shape[0] * shape[1])
    points = np.empty((flat_index.size, 4), dtype=np.float32)
    points[:, :3] = grid.geometry.centers(np.stack([ix, iy, iz], axis=1))
    points[:, 3] = grid.probability.ravel(order="F")[flat_index]
    msg = PointCloud2()
    msg.header.stamp = ns_to_time(grid.stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, int(flat_index.size)
    msg.fields = [
        PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, name in enumerate(("x", "y", "z", "occupancy"))
    ]
    msg.is_bigendian = False
    msg.point_step = 16
    msg.row_step = 16 * msg.width
    msg.is_dense = True
    msg.data = points.tobytes()
    return msg


# x, y, z FLOAT32 then the label INT32: 16 bytes a point, little-endian.
_LABELLED_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "<i4")])


def labelled_voxels_to_cloud(voxels: LabelledVoxels, *, frame_id: str, field: str) -> PointCloud2:
    """Voxel centres with a label as a PointCloud2: x, y, z FLOAT32 at 0/4/8, ``field`` INT32
    at 12 (-1: none). The voxel edge is not in the message: the receiver knows it (the
    ellipsoids' ``voxel_size``)."""
    points = np.empty(len(voxels.points), dtype=_LABELLED_DTYPE)
    xyz = np.asarray(voxels.points, dtype=np.float32).reshape(-1, 3)
    points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    points["label"] = np.asarray(voxels.labels, dtype=np.int32)
    msg = PointCloud2()
    msg.header.stamp = ns_to_time(voxels.stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, int(points.size)
    msg.fields = [
        PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, name in enumerate(("x", "y", "z"))
    ] + [PointField(name=field, offset=12, datatype=PointField.INT32, count=1)]
    msg.is_bigendian = False
    msg.point_step = _LABELLED_DTYPE.itemsize
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = True
    msg.data = points.tobytes()
    return msg


def labelled_voxels_from_cloud(
    msg: PointCloud2, *, field: str, voxel_size: float
) -> LabelledVoxels:
    """The voxels of a cloud written by :func:`labelled_voxels_to_cloud`.

    Raises:
        MessageError: other fields or layout, or a data length that is not width × height ×
            point_step.
    """
    layout = [(f.name, f.offset, f.datatype) for f in msg.fields]
    want = [("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32)]
    want += [("z", 8, PointField.FLOAT32), (field, 12, PointField.INT32)]
    if layout != want or msg.point_step != _LABELLED_DTYPE.itemsize or msg.is_bigendian:
        raise MessageError(
            f"labelled voxels: fields {[(n, o) for n, o, _ in layout]} with point_step "
            f"{msg.point_step}, expected x, y, z FLOAT32 and {field!r} INT32 at 0/4/8/12 with "
            f"point_step {_LABELLED_DTYPE.itemsize}, little-endian"
        )
    n = int(msg.width) * int(msg.height)
    if len(msg.data) != n * msg.point_step:
        raise MessageError(
            f"labelled voxels: data has {len(msg.data)} bytes, width × height × point_step = "
            f"{msg.width} × {msg.height} × {msg.point_step} = {n * msg.point_step}"
        )
    points = np.frombuffer(bytes(msg.data), dtype=_LABELLED_DTYPE)
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)
    return LabelledVoxels(
        stamp_ns=time_to_ns(msg.header.stamp),
        points=xyz,
        labels=points["label"].astype(np.int64),
        voxel_size=float(voxel_size),
    )
