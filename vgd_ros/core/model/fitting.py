"""The E and M steps of the model's per-frame fit: voxels to parts, parts to their voxels.

A part is a solid ellipsoid: centre ``c``, rotation ``R`` (columns = body axes) and semi-axes
``a`` along the body axes. For a voxel centre ``x`` its normalized distance

    r² = Σ_k ((R^T (x - c))_k / a_k)²

is below 1 inside the ellipsoid. A uniform solid ellipsoid has the Gaussian moments
``Σ = R diag(a²/5) R^T``, so r² is the Mahalanobis distance to the part's Gaussian, scaled by 5;
with mixture weights proportional to the parts' volumes (a uniform density of material) the
normalizing determinants cancel, and the most likely part of a voxel is the one of smallest r.
A voxel whose smallest r exceeds ``outlier_radius`` belongs to no part: it is the *outlier
class*, the unexplained matter that the detector (the decomposition) turns into new parts.

The M step fits each part's pose to its voxels by moments (the weighted rigid alignment of the
part's ellipsoid to the voxels' mean and principal axes): the centre is the voxels' mean; the
principal axes are matched to the predicted body axes (signs and order), and a rotation about a
body axis is taken only as far as the two other axes are told apart by their spread (about the
long axis of a round limb it is not observable, and stays as predicted). A joint
least-squares over all parts' centres then pulls each pair of connected parts towards
coinciding joint points (the pairwise potential of the Loose-Limbed graph), weighted against
each part's voxel count, so that a part with few or no voxels follows its neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgd_ros.core.model.kernels import fitted_rotations, nearest_parts, part_moments

__all__ = ["MomentFit", "assign_voxels", "constrain_centres", "fit_moments"]

# Variance of a uniform solid ellipsoid along a principal axis is a² / 5.
_ELLIPSOID_VARIANCE = 5.0


def assign_voxels(
    points: np.ndarray,
    centres: np.ndarray,
    rotations: np.ndarray,
    semi_axes: np.ndarray,
    *,
    outlier_radius: float,
) -> tuple[np.ndarray, np.ndarray]:
    """E step: the most likely part of every voxel, or none.

    Args:
        points: (n, 3) voxel centres, world frame, metres.
        centres, rotations, semi_axes: (K, 3), (K, 3, 3), (K, 3) the parts' ellipsoids (semi-axes
            along the body axes, positive).
        outlier_radius: largest normalized distance of an explained voxel.

    Returns:
        ``(index, radius)``: (n,) index of each voxel's part in ``0..K-1`` (-1: outlier) and
        (n,) its normalized distance to that part (to the nearest part for an outlier; inf with
        no parts). Ties go to the lower index.
    """
    n = len(points)
    index = np.empty(n, dtype=np.int64)
    best = np.empty(n)
    nearest_parts(
        np.ascontiguousarray(points, dtype=float),
        np.ascontiguousarray(centres, dtype=float).reshape(-1, 3),
        np.ascontiguousarray(rotations, dtype=float).reshape(-1, 3, 3),
        np.ascontiguousarray(semi_axes, dtype=float).reshape(-1, 3),
        index,
        best,
    )
    radius = np.sqrt(best)
    index[radius > outlier_radius] = -1
    return index, radius


@dataclass(frozen=True)
class MomentFit:
    """Parts' poses and shapes fitted to their voxels by moments (one row per part).

    Attributes:
        centre: (K, 3) mean of each part's voxels, metres.
        rotation: (K, 3, 3) body → world rotation: the prior's, turned towards the voxels'
            principal axes as far as they are observable.
        semi_axes: (K, 3) semi-axes of the uniform solid ellipsoid with the voxels' second
            moments, along the body axes of ``rotation``, metres.
        fill: (K,) voxel volume over that ellipsoid's volume: 1 for a solid ellipsoid, about
            0.9 for a cylinder, much lower for a bent or branching set (two pieces in one part).
        count: (K,) voxels of each part.
    """

    centre: np.ndarray
    rotation: np.ndarray
    semi_axes: np.ndarray
    fill: np.ndarray
    count: np.ndarray


def fit_moments(
    points: np.ndarray,
    index: np.ndarray,
    prior_rotations: np.ndarray,
    voxel_size: float,
    *,
    observable_gap: float,
) -> MomentFit:
    """M step: every part's voxel mean, principal axes and spread, all parts at once.

    Args:
        points: (n, 3) voxel centres, metres.
        index: (n,) part of each voxel in ``0..K-1`` (negative: none).
        prior_rotations: (K, 3, 3) the predicted body → world rotations.
        voxel_size: voxel edge, metres (each voxel is a cube, not a point: its own variance
            ``s² / 12`` is added along every axis).
        observable_gap: relative difference of two axes' variances from which the rotation
            about the third axis is fully taken from the voxels; below it, in proportion.

    A part without voxels gets its prior rotation, a zero centre and a fill of 0.
    """
    count, mean, covariance = part_moments(
        np.ascontiguousarray(points, dtype=float),
        np.asarray(index, dtype=np.int64),
        len(prior_rotations),
    )
    cov = covariance + np.eye(3) * voxel_size**2 / 12.0
    # The principal axes matched to the prior's body axes, the prior turned towards them.
    rotation, variances = fitted_rotations(
        cov, np.ascontiguousarray(prior_rotations, dtype=float), float(observable_gap)
    )
    empty = count == 0
    rotation[empty] = prior_rotations[empty]
    # The variances along the chosen body axes (not the principal ones where they differ).
    body_var = np.einsum("kia,kij,kja->ka", rotation, cov, rotation)
    semi_axes = np.sqrt(_ELLIPSOID_VARIANCE * np.maximum(body_var, 1e-12))
    volume = 4.0 / 3.0 * np.pi * np.prod(np.sqrt(_ELLIPSOID_VARIANCE * variances), axis=1)
    fill = np.where(empty, 0.0, count * voxel_size**3 / volume)
    return MomentFit(mean, rotation, semi_axes, fill, count.astype(np.int64))


def constrain_centres(
    centres: np.ndarray,
    weights: np.ndarray,
    edges: list[tuple[int, int, np.ndarray]],
    joint_weight: float,
) -> np.ndarray:
    """Centres that trade the fitted ones against coinciding joint points.

    Minimizes ``Σ_k w_k |c_k - ĉ_k|² + λ Σ_(a,b) |c_a + o_ab - c_b|²`` over the centres, where
    ``o_ab = R_a j_a - R_b j_b`` is the offset between the joint as part a and part b carry it
    (rotations held fixed): one linear solve of K unknowns per axis.

    Args:
        centres: (K, 3) fitted centres ĉ.
        weights: (K,) each fit's weight w (its voxel count; 0 for a part without voxels).
        edges: ``(a, b, o_ab)`` per connection, indices into the parts.
        joint_weight: λ, in voxels.
    """
    k = len(centres)
    if not edges or joint_weight <= 0.0:
        return centres
    # A part without voxels and without connections keeps its centre (a tiny pull to it).
    matrix = np.diag(np.maximum(weights, 1e-6)).astype(float)
    rhs = centres * np.maximum(weights, 1e-6)[:, None]
    for a, b, offset in edges:
        matrix[a, a] += joint_weight
        matrix[b, b] += joint_weight
        matrix[a, b] -= joint_weight
        matrix[b, a] -= joint_weight
        rhs[a] -= joint_weight * offset
        rhs[b] += joint_weight * offset
    return np.linalg.solve(matrix, rhs).reshape(k, 3)
