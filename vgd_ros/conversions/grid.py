"""Occupancy grids and voxel point clouds: rclpy messages ↔ core types."""

from __future__ import annotations

import array
import math

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from vgd_msgs.msg import OccupancyGrid3D

from vgd_ros.conversions.camera import ns_to_time, time_to_ns
from vgd_ros.core.types import GridGeometry, OccupancyGrid
from vgd_ros.errors import MessageError

__all__ = ["occupancy_from_msg", "occupancy_to_cloud", "occupancy_to_msg"]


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
