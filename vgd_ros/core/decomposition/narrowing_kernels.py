"""Compiled kernels of ``split_narrowings`` (numba): the profile of an ellipsoid's voxels along
its longest axis and the slice where it narrows (see
:func:`vgd_ros.core.decomposition.refine.split_narrowings`).

Compiled because the pass made a dozen array calls over every labelled voxel per ellipsoid.
Floating point: no ``fastmath``, every expression evaluated in the order written. Compiled code is
cached next to this file (``cache=True``); no kernel here calls a kernel or reads a constant of
another module, since numba's cache is keyed on the file of the compiled function only.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["narrowest_slice", "narrowing_profile", "prefix_quantiles"]


@numba.njit(cache=True)
def narrowing_profile(
    points: np.ndarray,
    lab: np.ndarray,
    e: int,
    center: np.ndarray,
    dirs: np.ndarray,
    semi: np.ndarray,
    sizes: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The voxels ``split_narrowings`` counts in the profile of ellipsoid ``e`` (see
    :func:`vgd_ros.core.decomposition.refine.split_narrowings`) and the slice of each along its
    longest axis. ``points`` (N, 3) voxel centres, ``lab`` (N,) their ellipsoids, ``center``,
    ``dirs``, ``semi`` the ellipsoid's fit, ``sizes`` the voxel count of every ellipsoid (float).

    Counted: the voxels labelled ``e``, and those inside the ellipsoid whose own ellipsoid has
    half of its voxels or more inside it. Returns their positions (ascending) and their slices,
    numbered from 0 at the lowest. One pass over the voxels instead of a dozen array calls over
    all of them per ellipsoid."""
    n = points.shape[0]
    inside = np.zeros(n, dtype=np.bool_)
    inside_count = np.zeros(sizes.shape[0], dtype=np.int64)
    for j in range(n):
        d0, d1, d2 = points[j, 0] - center[0], points[j, 1] - center[1], points[j, 2] - center[2]
        q = 0.0
        for i in range(3):
            t = (d0 * dirs[i, 0] + d1 * dirs[i, 1] + d2 * dirs[i, 2]) / semi[i]
            q = q + t * t
        if q <= 1.0 + 1e-9:
            inside[j] = True
            inside_count[lab[j]] += 1
    long_axis = 0
    for i in range(1, 3):
        if semi[i] > semi[long_axis]:
            long_axis = i
    a0, a1, a2 = dirs[long_axis, 0], dirs[long_axis, 1], dirs[long_axis, 2]
    counted = np.empty(n, dtype=np.int64)
    along = np.empty(n, dtype=np.int64)
    n_counted = 0
    for j in range(n):
        mostly_inside = inside_count[lab[j]] / max(sizes[lab[j]], 1.0) >= 0.5
        if (inside[j] and mostly_inside) or lab[j] == e:
            d0, d1, d2 = (
                points[j, 0] - center[0],
                points[j, 1] - center[1],
                points[j, 2] - center[2],
            )
            counted[n_counted] = j
            along[n_counted] = math.floor(d0 * a0 + d1 * a1 + d2 * a2)
            n_counted += 1
    along = along[:n_counted]
    along -= along.min()
    return counted[:n_counted], along


@numba.njit(cache=True)
def prefix_quantiles(values: np.ndarray, q: float) -> np.ndarray:
    """``np.quantile(values[:k + 1], q)`` (linear interpolation) for every k: each prefix kept
    sorted by insertion."""
    n = values.shape[0]
    ordered = np.empty(n)
    out = np.empty(n)
    for k in range(n):
        # Insert values[k] after the equal ones already there.
        i = k
        while i > 0 and ordered[i - 1] > values[k]:
            ordered[i] = ordered[i - 1]
            i -= 1
        ordered[i] = values[k]
        position = k * q
        low = math.floor(position)
        high = min(low + 1, k)
        a, b = ordered[low], ordered[high]
        out[k] = a + (b - a) * (position - low)
    return out


@numba.njit(cache=True)
def narrowest_slice(counts: np.ndarray, depth: float, min_side: int, side_quantile: float) -> int:
    """The slice of a profile to cut after (see
    :func:`vgd_ros.core.decomposition.refine._narrowest_slice`); -1 where none qualifies."""
    n = counts.shape[0]
    if n < 3:
        return -1
    values = counts.astype(np.float64)
    below = prefix_quantiles(values, side_quantile)
    above = prefix_quantiles(values[::-1].copy(), side_quantile)[::-1]
    total = np.cumsum(counts)
    best, best_ratio = -1, np.inf
    for k in range(1, n - 1):
        middle = values[k]
        lower, upper = below[k - 1], above[k + 1]
        side = min(lower, upper)
        ok = (
            lower >= (1.0 + depth) * middle
            and upper >= (1.0 + depth) * middle
            and side > middle
            and total[k] >= min_side
            and total[-1] - total[k] >= min_side
        )
        if ok and middle / side < best_ratio:
            best, best_ratio = k, middle / side
    return best
