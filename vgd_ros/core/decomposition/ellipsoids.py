"""One ellipsoid of the decomposition on its grid: the fit of step c (c.1, c.2 and eq. (1)-(2)),
which grid cells it covers, and its empty-voxel ratio (the validity criterion).

:mod:`vgd_ros.core.decomposition.vgd` grows and accepts the ellipsoids; these helpers are also
what :mod:`vgd_ros.core.evaluation.metrics` measures them with, so both agree by construction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vgd_ros.core.decomposition import ellipsoid_kernels
from vgd_ros.core.types import Ellipsoid, GridGeometry

if TYPE_CHECKING:
    from vgd_ros.core.decomposition.vgd import DecompositionParams

__all__ = ["correct_axes", "ellipsoid_empty_ratio", "ellipsoid_mask", "fit_ellipsoid"]


def correct_axes(
    directions: np.ndarray, lengths: np.ndarray, min_length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Replace the axes shorter than ``min_length`` (Simas et al. 2013, §5 step c.2).

    Args:
        directions: (3, 3) rows are unit axis directions, sorted by ``lengths`` (longest first).
        lengths: (3,) axis lengths, descending, any unit (the same as ``min_length``).
        min_length: minimal axis length.

    Returns:
        ``(directions, lengths)``: (3, 3) rows form a right-handed orthonormal frame with a
        deterministic sign (largest component of the first two rows positive), and (3,) lengths
        where every short axis got ``min_length``. Cases by the number of short axes: 3 → the
        world axes (a sphere of radius ``min_length``); 2 → A kept, B = A × n with n the world
        axis least collinear with A, C = A × B; 1 → A, B kept, C = A × B; 0 → C = A × B too,
        which only fixes its sign.

    References:
        Simas et al. 2013, §5 c.2 ("Check Ellipsoid's Validity").
    """
    return ellipsoid_kernels.correct_axes(
        np.ascontiguousarray(directions, dtype=float),
        np.ascontiguousarray(lengths, dtype=float),
        float(min_length),
    )


def fit_ellipsoid(
    points: np.ndarray, params: DecompositionParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit the ellipsoid of a voxel set (Simas et al. 2013, §5 c.1, c.2 and eq. (1)-(2)).

    Args:
        points: (N, 3) voxel centres in voxel units, N >= 1.
        params: decomposition parameters (``sigma_scale``, ``min_semi_axis``,
            ``extent_padding``, ``center``).

    Returns:
        ``(center, directions, semi_axes)``: (3,) centre in the units of ``points``; (3, 3) rows
        are unit axis directions forming a right-handed frame; (3,) semi-axis lengths in voxels,
        longest first.

    References:
        Simas et al. 2013, §5 c.1 ("Update Ellipsoid's Parameters"), c.2, eq. (1) and (2).
    """
    pts = np.asarray(points, dtype=float)
    # Moments about the first point keep the raw-moment covariance below accurate.
    ref = pts[0]
    rel = np.ascontiguousarray((pts - ref).T)
    center, dirs, semi = _fit(rel, len(pts), rel.sum(axis=1), rel @ rel.T, params)
    return center + ref, dirs, semi


def _fit(
    pts: np.ndarray, n: int, s1: np.ndarray, s2: np.ndarray, params: DecompositionParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_ellipsoid` on the first ``n`` columns of (3, N) points given their sum (3,)
    and moment matrix (3, 3)."""
    return ellipsoid_kernels.fit(
        pts,
        n,
        s1,
        np.ascontiguousarray(s2),
        params.sigma_scale,
        params.min_semi_axis,
        params.extent_padding,
        params.center == "extent",
    )


def _inside_box_of(
    center: np.ndarray, dirs: np.ndarray, semi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, inside)``: the lattice points of an ellipsoid's integer bounding box that lie
    inside it, as a boolean mask over the box whose voxel (0, 0, 0) is ``lo`` (3,)."""
    center = np.ascontiguousarray(center, dtype=float)
    lo, hi, m = ellipsoid_kernels.box_quadratic(
        center, np.ascontiguousarray(dirs, dtype=float), np.ascontiguousarray(semi, dtype=float)
    )
    return lo, ellipsoid_kernels.inside_box(lo, hi, center, m)


def _clipped(
    lo: np.ndarray, hi: np.ndarray, shape: tuple[int, ...]
) -> tuple[tuple[slice, ...], tuple[slice, ...]] | None:
    """Slices of the box [lo, hi] that lie in an array of ``shape``: into the box's own mask,
    and into the array; None when they do not overlap."""
    clo = np.maximum(lo, 0)
    chi = np.minimum(hi, np.asarray(shape) - 1)
    if np.any(chi < clo):
        return None
    sub = tuple(slice(a - b, c - b + 1) for a, b, c in zip(clo, lo, chi, strict=True))
    box = tuple(slice(a, c + 1) for a, c in zip(clo, chi, strict=True))
    return sub, box


def _world_inside(
    ellipsoid: Ellipsoid, geometry: GridGeometry
) -> tuple[np.ndarray, tuple[tuple[slice, ...], tuple[slice, ...]] | None]:
    """The inside mask of a world ellipsoid over its box in grid indices, and the box's slices
    into the grid (see :func:`_clipped`)."""
    res = geometry.resolution
    center = (np.asarray(ellipsoid.center, float) - np.asarray(geometry.origin, float)) / res
    lo, inside = _inside_box_of(center, ellipsoid.rotation.T, ellipsoid.semi_axes / res)
    return inside, _clipped(lo, lo + np.array(inside.shape) - 1, geometry.shape)


def ellipsoid_mask(ellipsoid: Ellipsoid, geometry: GridGeometry) -> np.ndarray:
    """Rasterise an ellipsoid: voxels of the grid whose centre lies inside it.

    Args:
        ellipsoid: an ellipsoid in world coordinates (metres).
        geometry: the grid.

    Returns:
        Boolean array of shape ``geometry.shape``.

    References:
        Simas et al. 2013, §5 c ("all the occupied voxels that are inside the obtained shape").
    """
    inside, clipped = _world_inside(ellipsoid, geometry)
    out = np.zeros(geometry.shape, dtype=bool)
    if clipped is not None:
        sub, box = clipped
        out[box] = inside[sub]
    return out


def ellipsoid_empty_ratio(
    ellipsoid: Ellipsoid, occupied: np.ndarray, geometry: GridGeometry
) -> float:
    """Fraction of the grid cells inside an ellipsoid that are not occupied.

    Args:
        ellipsoid: an ellipsoid in world coordinates (metres).
        occupied: boolean array of shape ``geometry.shape``.
        geometry: the grid.

    Returns:
        The empty ratio in [0, 1]; lattice cells of the ellipsoid outside the grid count as
        empty, as in :func:`decompose`; 1.0 if no voxel centre lies inside.

    References:
        Simas et al. 2013, §5 c (validity: "rate of empty voxels within the shapes").
    """
    inside, clipped = _world_inside(ellipsoid, geometry)
    n_inside = int(np.count_nonzero(inside))
    if n_inside == 0 or clipped is None:
        return 1.0
    sub, box = clipped
    n_occ = int(np.count_nonzero(inside[sub] & np.asarray(occupied)[box]))
    return (n_inside - n_occ) / n_inside
