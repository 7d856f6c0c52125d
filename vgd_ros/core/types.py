"""Value types shared by the pipeline stages.

Conventions used everywhere in :mod:`vgd_ros.core`:

* Units are SI (metres, seconds, radians), frames follow REP 103.
* The world frame is z-up. A camera's frame is its *optical* frame (REP 103: z forward, x right,
  y down). A world point ``X`` maps to the camera frame as ``x_cam = R @ X + t``.
* A voxel grid is indexed ``[ix, iy, iz]`` (numpy shape ``(nx, ny, nz)``); the centre of voxel
  ``(ix, iy, iz)`` is ``origin + resolution * (ix, iy, iz)``. When a grid is flattened into a
  message, x varies fastest (``index = ix + nx * (iy + ny * iz)``, i.e. ``ravel(order="F")``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CameraModel",
    "DecompositionResult",
    "Ellipsoid",
    "GridGeometry",
    "Joint",
    "OccupancyGrid",
    "Rig",
    "Silhouettes",
]


@dataclass(frozen=True)
class CameraModel:
    """A calibrated pinhole camera with optional plumb_bob / rational_polynomial distortion.

    Attributes:
        name: camera name, also the prefix of its topics (``<name>/image_raw``).
        width, height: image size in pixels.
        K: (3, 3) intrinsic matrix in pixels.
        D: distortion coefficients as in ``sensor_msgs/CameraInfo.d`` (may be empty).
        distortion_model: ``"plumb_bob"``, ``"rational_polynomial"`` or ``""`` (none).
        R: (3, 3) rotation world → optical frame.
        t: (3,) translation world → optical frame, metres.
        frame_id: the optical frame's id, as ``CameraInfo.header.frame_id`` names it; empty for
            a camera built in memory (a synthetic rig), whose optical frame is then
            ``<name>_optical`` (see :attr:`optical_frame_id`).
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    distortion_model: str
    R: np.ndarray
    t: np.ndarray
    frame_id: str = ""

    @property
    def optical_frame_id(self) -> str:
        """The id of the optical frame: ``frame_id``, or ``<name>_optical`` when that is empty."""
        return self.frame_id or f"{self.name}_optical"

    @property
    def center(self) -> np.ndarray:
        """Optical centre in the world frame, metres, shape (3,)."""
        return -self.R.T @ self.t

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels, honouring the lens distortion.

        Args:
            points: (N, 3) world coordinates, metres.

        Returns:
            ``(uv, depth)``: (N, 2) pixel coordinates (x right, y down; pixel centres at integer
            values) and (N,) depth along the optical axis, metres. Points behind the camera get
            a depth <= 0 and meaningless ``uv``.
        """
        cam = points @ self.R.T + self.t
        depth = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = cam[:, 0] / depth
            y = cam[:, 1] / depth
        d = np.zeros(8)
        d[: min(8, len(self.D))] = np.asarray(self.D, dtype=float)[:8]
        if np.any(d):
            k1, k2, p1, p2, k3, k4, k5, k6 = d
            r2 = x * x + y * y
            radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
            xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x, y = xd, yd
        K = self.K
        u = K[0, 0] * x + K[0, 1] * y + K[0, 2]
        v = K[1, 1] * y + K[1, 2]
        return np.stack([u, v], axis=1), depth


@dataclass(frozen=True)
class Rig:
    """The calibrated camera rig: cameras in a fixed order, poses in ``frame_id``."""

    frame_id: str
    cameras: tuple[CameraModel, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)


@dataclass(frozen=True)
class Silhouettes:
    """One synchronized set of foreground-probability images.

    Attributes:
        stamp_ns: capture stamp of the set, nanoseconds: the latest of its source images' stamps
            (the synchronizer's set stamp); the fused grid and everything after it carry it.
        names: camera names, in the same order as ``probabilities``.
        probabilities: one (H, W) float32 image per camera, values in [0, 1]; or uint8 levels
            (P × 255, as mono8 carries them) where a producer keeps them, which
            :class:`~vgd_ros.core.fusion.occupancy.OccupancyFusion` reads without a float round
            trip.
        source_stamps_ns: capture stamp of each camera's source image, nanoseconds, same order
            (they differ from ``stamp_ns`` by up to the synchronizer's tolerance); empty where
            the producer does not know them (the fusion does not need them).
        frame_ids: each camera's optical frame id, same order; empty where unknown.

    Raises:
        ValueError: ``source_stamps_ns`` or ``frame_ids`` neither empty nor one per camera.
    """

    stamp_ns: int
    names: tuple[str, ...]
    probabilities: tuple[np.ndarray, ...]
    source_stamps_ns: tuple[int, ...] = ()
    frame_ids: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("source_stamps_ns", "frame_ids"):
            value = getattr(self, name)
            if value and len(value) != len(self.names):
                raise ValueError(
                    f"{name} must be empty or have one entry per camera of {self.names!r}, "
                    f"got {value!r}"
                )


@dataclass(frozen=True)
class GridGeometry:
    """Placement of a regular voxel grid in the world frame.

    Attributes:
        origin: (3,) centre of voxel (0, 0, 0), metres.
        resolution: edge length of a voxel, metres.
        shape: ``(nx, ny, nz)``.
    """

    origin: np.ndarray
    resolution: float
    shape: tuple[int, int, int]

    def centers(self, indices: np.ndarray) -> np.ndarray:
        """World coordinates (N, 3) of the centres of voxels given as (N, 3) integer indices."""
        return self.origin + self.resolution * np.asarray(indices, dtype=float)

    def all_centers(self) -> np.ndarray:
        """World coordinates of every voxel centre, shape (nx*ny*nz, 3), x fastest."""
        ix, iy, iz = np.meshgrid(*(np.arange(n) for n in self.shape), indexing="ij")
        idx = np.stack([a.ravel(order="F") for a in (ix, iy, iz)], axis=1)
        return self.centers(idx)


@dataclass(frozen=True)
class OccupancyGrid:
    """Occupancy probabilities of a voxel grid at one capture instant.

    Attributes:
        stamp_ns: capture stamp of the source images, nanoseconds.
        geometry: where the grid lies.
        probability: float32 array of shape ``geometry.shape``, P(occupied) in [0, 1].
        threshold: probability at or above which a voxel counts as occupied.
    """

    stamp_ns: int
    geometry: GridGeometry
    probability: np.ndarray
    threshold: float

    @property
    def occupied(self) -> np.ndarray:
        """Boolean mask of occupied voxels, shape ``geometry.shape``.

        The threshold is taken in the probabilities' own type, so that a voxel exactly at it is
        occupied whatever the threshold's type (a float64 0.7 exceeds the float32 0.7).
        """
        probability = np.asarray(self.probability)
        return probability >= probability.dtype.type(self.threshold)


@dataclass(frozen=True)
class Ellipsoid:
    """One accepted ellipsoid of the decomposition (a candidate rigid part).

    Attributes:
        id: index of the ellipsoid in its frame's decomposition (0, 1, ...).
        center: (3,) world coordinates, metres.
        axes: (3, 3) rows are the principal semi-axis vectors (direction × length, metres),
            longest first, forming a right-handed frame.
        n_voxels: number of occupied voxels assigned to it.
        empty_ratio: fraction of grid cells inside the ellipsoid that are not occupied.
        group: index of the connected component (object) the ellipsoid was grown in.
    """

    id: int
    center: np.ndarray
    axes: np.ndarray
    n_voxels: int
    empty_ratio: float
    group: int = 0

    @property
    def semi_axes(self) -> np.ndarray:
        """(3,) semi-axis lengths, metres, longest first."""
        return np.linalg.norm(self.axes, axis=1)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation whose columns are the unit axis directions (body → world)."""
        return (self.axes / self.semi_axes[:, None]).T


@dataclass(frozen=True)
class Joint:
    """A joint between two ellipsoids whose voxels touch.

    Attributes:
        id: index of the joint in its frame (0, 1, ...).
        ellipsoid_a, ellipsoid_b: ids of the two ellipsoids, ``ellipsoid_a < ellipsoid_b``.
        position: (3,) world coordinates, metres (mean of the contact pairs' midpoints).
        v1, v2: (3,) vectors from the joint to the centres of ``ellipsoid_a`` and ``ellipsoid_b``.
        n_contacts: number of neighbouring voxel pairs between the two ellipsoids.
    """

    id: int
    ellipsoid_a: int
    ellipsoid_b: int
    position: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    n_contacts: int


@dataclass(frozen=True)
class DecompositionResult:
    """Volume Geometric Decomposition of one occupancy grid.

    Attributes:
        stamp_ns: capture stamp of the source images.
        geometry: the grid the labels refer to.
        ellipsoids: accepted ellipsoids, ids 0..n-1.
        joints: joints between them.
        labels: int32 array of shape ``geometry.shape``: ellipsoid id of each assigned voxel,
            -1 for voxels assigned to none (empty, or analyzed and rejected).
    """

    stamp_ns: int
    geometry: GridGeometry
    ellipsoids: tuple[Ellipsoid, ...]
    joints: tuple[Joint, ...]
    labels: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class LabelledVoxels:
    """Voxel centres of one frame with a label each (an ellipsoid or a part id).

    Attributes:
        stamp_ns: capture stamp, nanoseconds.
        points: (n, 3) voxel centres, world frame, metres (float32 values, as a PointCloud2
            carries them).
        labels: (n,) int64 label of each voxel, -1 for none.
        voxel_size: voxel edge, metres.
    """

    stamp_ns: int
    points: np.ndarray
    labels: np.ndarray
    voxel_size: float
