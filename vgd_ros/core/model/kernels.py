"""Compiled loops of the model's per-frame fit (numba): the E step's nearest part of every voxel,
the M step's moments of every part and the rotations fitted to them, and the touching voxel pairs
of two labels.

They ran as numpy passes over every voxel once per part (the E step, 5 rounds a frame), once per
moment (the M step) or once per neighbour offset over the voxels' bounding box (the contacts):
more than half of the model's time a frame on the dancer. Here each voxel is visited once. The
rotations fitted to the moments were some 60 numpy calls on (K, 3, 3) arrays per round (0.7 ms
for 18 parts, a fifth of the update); here one loop over the parts. No
``fastmath``: every expression is evaluated in the order written, so the results are
reproducible bit for bit on one machine.
Cached next to this file (``cache=True``); ``make setup`` compiles them (:mod:`vgd_ros.warmup`).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["fitted_rotations", "nearest_parts", "part_moments", "touching_voxels"]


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
    points: np.ndarray, index: np.ndarray, n_parts: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each part's voxel count (K,), mean (K, 3) and covariance (K, 3, 3, about the mean, over
    the count) of the rows of ``points`` (n, 3) of part ``index`` (n,) in ``0..n_parts-1``;
    rows of a negative index are left out. A part without rows gets zeros.

    The products are summed about the mean of all included rows, which keeps them well
    conditioned far from the origin."""
    count = np.zeros(n_parts)
    origin = np.zeros(3)
    included = 0
    for i in range(points.shape[0]):
        if index[i] >= 0:
            included += 1
            for a in range(3):
                origin[a] += points[i, a]
    if included:
        origin /= included
    first = np.zeros((n_parts, 3))
    second = np.zeros((n_parts, 3, 3))
    local = np.empty(3)
    for i in range(points.shape[0]):
        k = index[i]
        if k < 0:
            continue
        count[k] += 1.0
        for a in range(3):
            local[a] = points[i, a] - origin[a]
        for a in range(3):
            first[k, a] += local[a]
            for b in range(a, 3):
                second[k, a, b] += local[a] * local[b]
    mean = np.zeros((n_parts, 3))
    covariance = np.zeros((n_parts, 3, 3))
    for k in range(n_parts):
        if count[k] == 0:
            continue
        for a in range(3):
            mean[k, a] = first[k, a] / count[k]
        for a in range(3):
            for b in range(a, 3):
                c = second[k, a, b] / count[k] - mean[k, a] * mean[k, b]
                covariance[k, a, b] = c
                covariance[k, b, a] = c
        for a in range(3):
            mean[k, a] += origin[a]
    return count, mean, covariance


# The 6 permutations of three axes, in lexicographic order (the first best match wins a tie).
_PERMUTATIONS = np.array(
    [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]], dtype=np.int64
)
# The two other axes of each axis.
_OTHERS = np.array([[1, 2], [0, 2], [0, 1]], dtype=np.int64)


@numba.njit(cache=True)
def _rotate_by(w: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``exp([w]×) @ rotation`` (Rodrigues' formula; the rotation vector w in radians)."""
    theta = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < 1e-8:
        a, b = 1.0, 0.5
    else:
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta**2
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return (np.eye(3) + a * k + b * (k @ k)) @ rotation


@numba.njit(cache=True)
def _column_dot(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """Column i of a (3, 3) dotted with column j of b."""
    return a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@numba.njit(cache=True)
def fitted_rotations(
    covariances: np.ndarray, priors: np.ndarray, observable_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each part's rotation fitted to the covariance of its voxels, and the covariance's
    eigenvalues (ascending).

    The principal axes of ``covariances`` (K, 3, 3) are matched to the body axes of ``priors``
    (K, 3, 3, body → world): the permutation of largest alignment, each axis signed towards its
    body axis, the frame made right-handed by turning the least aligned axis. The prior is then
    turned towards them as far as they are told apart: first the most distinct axis is aligned
    (no spin about it), then the spin about it aligns the two others. Each step is taken in
    proportion to the relative gap of the variances that define it, up to ``observable_gap``;
    where the variances are equal the axes are arbitrary, and following them would make the
    rotation a random walk.
    """
    n_parts = covariances.shape[0]
    rotations = np.empty((n_parts, 3, 3))
    eigenvalues = np.empty((n_parts, 3))
    observed = np.empty((3, 3))
    var = np.empty(3)
    dots = np.empty(3)
    distinct = np.empty(3)
    for k in range(n_parts):
        prior = np.ascontiguousarray(priors[k])
        values, vectors = np.linalg.eigh(np.ascontiguousarray(covariances[k]))
        eigenvalues[k] = values
        best, chosen = -1.0, 0
        for p in range(6):
            score = 0.0
            for i in range(3):
                score += abs(_column_dot(prior, i, vectors, _PERMUTATIONS[p, i]))
            if score > best:
                best, chosen = score, p
        for i in range(3):
            observed[:, i] = vectors[:, _PERMUTATIONS[chosen, i]]
            var[i] = values[_PERMUTATIONS[chosen, i]]
            dots[i] = _column_dot(observed, i, prior, i)
            if dots[i] < 0:
                observed[:, i] = -observed[:, i]
        if np.linalg.det(observed) < 0:
            worst = np.argmin(np.abs(dots))
            observed[:, worst] = -observed[:, worst]
        for i in range(3):
            distinct[i] = np.inf
            for j in _OTHERS[i]:
                distinct[i] = min(distinct[i], abs(var[i] - var[j]) / max(var[i], var[j]))
        axis = np.argmax(distinct)
        cross = np.cross(prior[:, axis], observed[:, axis])
        norm = np.sqrt(cross @ cross)
        angle = np.arctan2(norm, _column_dot(prior, axis, observed, axis))
        step = min(max(distinct[axis] / observable_gap, 0.0), 1.0)
        aligned = _rotate_by(cross / (norm if norm > 1e-12 else 1.0) * (angle * step), prior)
        i, j = _OTHERS[axis, 0], _OTHERS[axis, 1]
        u = aligned[:, axis].copy()
        seen = observed[:, i].copy()
        target = seen - u * (u @ seen)
        current = aligned[:, i].copy()
        spin = np.arctan2(u @ np.cross(current, target), current @ target)
        gap = abs(var[i] - var[j]) / max(var[i], var[j])
        rotations[k] = _rotate_by(u * (spin * min(max(gap / observable_gap, 0.0), 1.0)), aligned)
    return rotations, eigenvalues
