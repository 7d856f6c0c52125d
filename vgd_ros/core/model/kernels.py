"""Compiled loops of the model's per-frame fit (numba): the E step's nearest part of every voxel,
the M step's moments of every part, and the touching voxel pairs of two labels.

They ran as numpy passes over every voxel once per part (the E step, 5 rounds a frame), once per
moment (the M step) or once per neighbour offset over the voxels' bounding box (the contacts):
more than half of the model's time a frame on the dancer. Here each voxel is visited once. No
``fastmath``: every expression is evaluated in the order written, so the results are
reproducible bit for bit on one machine.
Cached next to this file (``cache=True``); ``make setup`` compiles them (:mod:`vgd_ros.warmup`).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["nearest_parts", "part_moments", "touching_voxels"]


@numba.njit(cache=True)
def nearest_parts(
    points: np.ndarray,
    centres: np.ndarray,
    rotations: np.ndarray,
    semi_axes: np.ndarray,
    index: np.ndarray,
    r2: np.ndarray,
) -> None:
    """For every voxel (rows of ``points``), the part (rows of ``centres`` (K, 3), ``rotations``
    (K, 3, 3) body → world, ``semi_axes`` (K, 3)) of smallest squared normalized distance
    ``Σ_b (body_b / semi_b)²``, into ``index`` (-1 with no parts) and ``r2`` (inf with none).
    Ties go to the lower part index."""
    for i in range(points.shape[0]):
        best = np.inf
        holder = -1
        for k in range(centres.shape[0]):
            dx = points[i, 0] - centres[k, 0]
            dy = points[i, 1] - centres[k, 1]
            dz = points[i, 2] - centres[k, 2]
            q = 0.0
            for b in range(3):
                body = dx * rotations[k, 0, b] + dy * rotations[k, 1, b] + dz * rotations[k, 2, b]
                s = semi_axes[k, b]
                q += body * (body / (s * s))
            if q < best:
                best = q
                holder = k
        index[i] = holder
        r2[i] = best


@numba.njit(cache=True)
def touching_voxels(
    ijk: np.ndarray, labels: np.ndarray, shape: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The voxel pairs of different labels that are neighbours: ``ijk`` (n, 3) distinct cells of
    a box of ``shape`` whose border holds none, ``labels`` (n,), ``offsets`` (m, 3) half of the
    neighbourhood (each pair is found once). Returns the positions ``(a, b)`` of each pair, in
    the order of ``a``, then of the offsets."""
    position = np.full(shape[0] * shape[1] * shape[2], -1, dtype=np.int64)
    flat = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    for v in range(flat.shape[0]):
        position[flat[v]] = v
    steps = (offsets[:, 0] * shape[1] + offsets[:, 1]) * shape[2] + offsets[:, 2]
    found = 0
    for v in range(flat.shape[0]):
        for o in range(steps.shape[0]):
            u = position[flat[v] + steps[o]]
            if u >= 0 and labels[u] != labels[v]:
                found += 1
    first = np.empty(found, dtype=np.int64)
    second = np.empty(found, dtype=np.int64)
    found = 0
    for v in range(flat.shape[0]):
        for o in range(steps.shape[0]):
            u = position[flat[v] + steps[o]]
            if u >= 0 and labels[u] != labels[v]:
                first[found] = v
                second[found] = u
                found += 1
    return first, second


@numba.njit(cache=True)
def part_moments(
    local: np.ndarray, index: np.ndarray, n_parts: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each part's voxel count, coordinate sums (K, 3) and sums of coordinate products (K, 3, 3)
    over the rows of ``local`` (n, 3) of part ``index`` (n,), in ``0..n_parts-1``; one pass."""
    count = np.zeros(n_parts)
    first = np.zeros((n_parts, 3))
    second = np.zeros((n_parts, 3, 3))
    for i in range(local.shape[0]):
        k = index[i]
        count[k] += 1.0
        for a in range(3):
            first[k, a] += local[i, a]
            for b in range(a, 3):
                second[k, a, b] += local[i, a] * local[i, b]
    for k in range(n_parts):
        for a in range(3):
            for b in range(a + 1, 3):
                second[k, b, a] = second[k, a, b]
    return count, first, second
