"""Occupancy grids and voxel point clouds: rclpy messages ↔ core types."""

from __future__ import annotations

import array

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField
from vgd_msgs.msg import OccupancyGrid3D

from vgd_ros.conversions.camera import check_coordinates, ns_to_time, time_to_ns
from vgd_ros.core.decomposition.labels import voxel_points
from vgd_ros.core.types import GridGeometry, LabelledVoxels, OccupancyGrid
from vgd_ros.errors import MessageError

__all__ = [
    "RESOLUTION_RANGE_M",
    "labelled_voxels_from_cloud",
    "labelled_voxels_to_cloud",
    "occupancy_from_msg",
    "occupancy_to_cloud",
    "occupancy_to_msg",
]

#: Voxel edge lengths a grid message may carry, metres. Outside them the decomposition's
#: geometry under- or overflows float64 (1e-300 m ended the model's SVD, 1e160 m gave infinite
#: axes); no rig measures below a micrometre or above a kilometre a voxel.
RESOLUTION_RANGE_M = (1e-6, 1e3)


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
        MessageError: a size that does not match the number of values, a resolution outside
            :data:`RESOLUTION_RANGE_M` (or NaN), an origin or far corner beyond
            :data:`~vgd_ros.conversions.camera.MAX_COORDINATE_M` (or not finite), a threshold
            or a probability outside [0, 1] (or NaN).
    """
    shape = (int(msg.size_x), int(msg.size_y), int(msg.size_z))
    n = shape[0] * shape[1] * shape[2]
    if len(msg.probability) != n:
        raise MessageError(
            f"occupancy: probability has {len(msg.probability)} values, size_x × size_y × "
            f"size_z = {shape[0]} × {shape[1]} × {shape[2]} = {n}"
        )
    low, high = RESOLUTION_RANGE_M
    if not low <= msg.resolution <= high:  # NaN fails both
        raise MessageError(
            f"occupancy: resolution {msg.resolution!r} m is not in [{low:g}, {high:g}] m"
        )
    origin = np.array([msg.origin.x, msg.origin.y, msg.origin.z])
    check_coordinates("occupancy: origin", origin)
    check_coordinates("occupancy: far corner", origin + msg.resolution * np.array(shape))
    if not 0.0 <= msg.threshold <= 1.0:
        raise MessageError(f"occupancy: threshold {msg.threshold!r} is not in [0, 1]")
    flat = np.frombuffer(msg.probability, dtype=np.float32) if n else np.zeros(0, np.float32)
    # One pass for the usual case; NaN compares false, so it fails both bounds.
    if n and not (flat.min() >= 0.0 and flat.max() <= 1.0 and not np.isnan(flat).any()):
        bad = flat[~((flat >= 0.0) & (flat <= 1.0))]
        raise MessageError(f"occupancy: probability {float(bad[0])!r} is not in [0, 1]")
    return OccupancyGrid(
        stamp_ns=time_to_ns(msg.header.stamp),
        geometry=GridGeometry(origin=origin, resolution=float(msg.resolution), shape=shape),
        probability=flat.reshape(shape, order="F"),
        threshold=float(msg.threshold),
    )


def _cloud(stamp_ns: int, frame_id: str, points: np.ndarray) -> PointCloud2:
    """A dense, little-endian, one-row PointCloud2 of a structured array of 4-byte fields."""
    types = {np.dtype("<f4"): PointField.FLOAT32, np.dtype("<i4"): PointField.INT32}
    msg = PointCloud2()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, int(points.size)
    msg.fields = [
        PointField(name=name, offset=offset, datatype=types[dtype], count=1)
        for name, (dtype, offset) in points.dtype.fields.items()
    ]
    msg.is_bigendian = False
    msg.point_step = points.dtype.itemsize
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = True
    msg.data = points.tobytes()
    return msg


def _xyz_and(field: str, dtype: str) -> np.dtype:
    """x, y, z FLOAT32 at 0/4/8, then ``field`` at 12: 16 bytes a point, little-endian."""
    return np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), (field, dtype)])


def _with_xyz(points_xyz: np.ndarray, dtype: np.dtype) -> np.ndarray:
    points = np.empty(len(points_xyz), dtype=dtype)
    xyz = np.asarray(points_xyz, dtype=np.float32).reshape(-1, 3)
    points["x"], points["y"], points["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    return points


def occupancy_to_cloud(grid: OccupancyGrid, *, frame_id: str) -> PointCloud2:
    """Centres of the occupied voxels as a PointCloud2 (x, y, z, occupancy: FLOAT32 at 0/4/8/12).

    Points are in the order of the grid's memory (x fastest), so the cloud is deterministic.
    """
    centres, flat_index = voxel_points(grid.geometry, grid.occupied)
    points = _with_xyz(centres, _xyz_and("occupancy", "<f4"))
    points["occupancy"] = grid.probability.ravel(order="F")[flat_index]
    return _cloud(grid.stamp_ns, frame_id, points)


def labelled_voxels_to_cloud(voxels: LabelledVoxels, *, frame_id: str, field: str) -> PointCloud2:
    """Voxel centres with a label as a PointCloud2: x, y, z FLOAT32 at 0/4/8, ``field`` INT32
    at 12 (-1: none). The voxel edge is not in the message: the receiver knows it (the
    ellipsoids' ``voxel_size``)."""
    points = _with_xyz(voxels.points, _xyz_and(field, "<i4"))
    points[field] = np.asarray(voxels.labels, dtype=np.int32)
    return _cloud(voxels.stamp_ns, frame_id, points)


def labelled_voxels_from_cloud(
    msg: PointCloud2, *, field: str, voxel_size: float
) -> LabelledVoxels:
    """The voxels of a cloud written by :func:`labelled_voxels_to_cloud`.

    Raises:
        MessageError: other fields or layout, or a data length that is not width × height ×
            point_step.
    """
    dtype = _xyz_and(field, "<i4")
    layout = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    want = [("x", 0, PointField.FLOAT32, 1), ("y", 4, PointField.FLOAT32, 1)]
    want += [("z", 8, PointField.FLOAT32, 1), (field, 12, PointField.INT32, 1)]
    if layout != want or msg.point_step != dtype.itemsize or msg.is_bigendian:
        raise MessageError(
            f"labelled voxels: fields {[(n, o) for n, o, _, _ in layout]} with point_step "
            f"{msg.point_step}, expected x, y, z FLOAT32 and {field!r} INT32 at 0/4/8/12 with "
            f"point_step {dtype.itemsize}, little-endian"
        )
    n = int(msg.width) * int(msg.height)
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        raise MessageError(
            f"labelled voxels: row_step {msg.row_step} is not width × point_step = "
            f"{msg.width} × {msg.point_step} (padded rows are not read)"
        )
    if len(msg.data) != n * msg.point_step:
        raise MessageError(
            f"labelled voxels: data has {len(msg.data)} bytes, width × height × point_step = "
            f"{msg.width} × {msg.height} × {msg.point_step} = {n * msg.point_step}"
        )
    points = np.frombuffer(bytes(msg.data), dtype=dtype)
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)
    if not np.all(np.isfinite(xyz)):
        raise MessageError("labelled voxels: a point is not finite (voxel centres always are)")
    return LabelledVoxels(
        stamp_ns=time_to_ns(msg.header.stamp),
        points=xyz,
        labels=points[field].astype(np.int64),
        voxel_size=float(voxel_size),
    )
