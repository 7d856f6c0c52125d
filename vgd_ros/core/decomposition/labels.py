"""The occupied voxels of a grid as a point list, labelled with their ellipsoid."""

from __future__ import annotations

import numpy as np

from vgd_ros.core.types import DecompositionResult, GridGeometry, LabelledVoxels, OccupancyGrid

__all__ = ["ellipsoid_voxels", "voxel_points"]


def voxel_points(geometry: GridGeometry, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres of the voxels of ``mask`` in grid memory order (x fastest) and their flat index.

    The centres are rounded to float32, what the point clouds carry, so that the offline runner
    and the nodes (which read them from a cloud) label the very same numbers.

    Returns:
        ``(points, flat)``: (n, 3) float64 centres, (n,) Fortran-order flat indices.
    """
    points, flat, _ = _voxel_points(geometry, np.asarray(mask))
    return points, flat


def _voxel_points(
    geometry: GridGeometry, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`voxel_points` and the voxels' (n, 3) indices.

    The voxels are found in the mask's memory order: the pipeline's grids are Fortran-ordered,
    where ``ravel(order="F")`` is a view; a C-ordered mask is scanned in C order and sorted,
    since ``ravel(order="F")`` of it copies the whole grid with strided reads (17 ms a frame at
    128³ against 5)."""
    nx, ny, nz = mask.shape
    if mask.flags.f_contiguous:
        flat = np.flatnonzero(mask.ravel(order="F"))
        ijk = np.stack([flat % nx, (flat // nx) % ny, flat // (nx * ny)], axis=1)
    else:
        c_flat = np.flatnonzero(mask)
        ijk = np.stack([c_flat // (ny * nz), (c_flat // nz) % ny, c_flat % nz], axis=1)
        flat = ijk[:, 0] + nx * (ijk[:, 1] + ny * ijk[:, 2])
        order = np.argsort(flat)
        ijk, flat = ijk[order], flat[order]
    return geometry.centers(ijk).astype(np.float32).astype(np.float64), flat, ijk


def ellipsoid_voxels(result: DecompositionResult, grid: OccupancyGrid) -> LabelledVoxels:
    """The occupied voxels of ``grid`` labelled with their ellipsoid of ``result``."""
    points, _, ijk = _voxel_points(grid.geometry, grid.occupied)
    labels = result.labels[ijk[:, 0], ijk[:, 1], ijk[:, 2]].astype(np.int64)
    return LabelledVoxels(grid.stamp_ns, points, labels, float(grid.geometry.resolution))
