"""Volume Geometric Decomposition (VGD) of an occupancy grid into ellipsoids and joints.

The occupied voxels of a grid are split into ellipsoids (candidate rigid parts) that keep the
fraction of empty cells inside them small; ellipsoids whose voxels touch are linked by joints.
The algorithm is the one of Simas et al. (2013), section 5 (steps a–d below, see DESIGN §4.2);
every choice the paper leaves open is a field of :class:`DecompositionParams`.

Readings of the paper where it is silent or ambiguous (besides the parameters):

* "Inside" an ellipsoid means the voxel *centre* is inside; the empty-voxel ratio is the share
  of those cells not occupied by any object, cells outside the grid counting as empty.
* The expansion's BFS runs over *free* voxels: occupied and not assigned to an ellipsoid
  (analyzed voxels included: they never seed again, but an ellipsoid may still take them, per
  step c's "not yet been assigned to any ellipsoid"). It stays in the seed's object, and so does
  the inclusion of the voxels inside the ellipsoid, so that every ellipsoid belongs to exactly
  one object (its ``group``).
* BFS levels are counted from the *current* search centre: level k is the set of free voxels at
  most k BFS steps from it, recomputed when the centre moves (that is what makes moving the
  centre "favorable to their growth"). The voxels gathered so far are kept (they only grow), and
  every refit uses all of them.
* The stop on the empty ratio is checked on the refitted ellipsoid before its inclusion step;
  the state kept is the last one that passed, with the voxels gathered up to it.
* An accepted ellipsoid's voxels are the free voxels of its object that it *encloses* (step d:
  "must enclose a minimum number of occupied voxels"); voxels the fit used but the ellipsoid
  does not enclose stay free and may seed again, so every assigned voxel lies inside its
  ellipsoid. A rejected ellipsoid's gathered voxels become analyzed.
* A seed voxel alone is a valid state (its ellipsoid is the lone-voxel sphere), the fallback if
  the very first expansion is already invalid.

Implementation notes (why it is fast enough for a 128³ grid in pure numpy/scipy):

* The working arrays are cropped to the occupied bounding box, padded with empty voxels on every
  side and flattened in C order, so a voxel's neighbours are ``flat + offset`` with no bounds
  checks; a BFS level is one vectorised gather over the frontier.
* The ellipsoid of a lone seed voxel is the same for every seed, so its cells are precomputed as
  flat offsets; the many tiny leftover components cost a gather instead of a fit.
* Connected components (step a) are labelled once with :func:`scipy.ndimage.label`; after each
  ellipsoid only the components it touched are relabelled, inside their bounding boxes. Taking the
  component whose first voxel comes first in raster order is the same as scanning the grid for
  the first unanalysed occupied voxel and running a BFS from it, as the paper does.
* Inside-ellipsoid tests run over the ellipsoid's bounding box only, with the quadratic form
  evaluated separably (one 2-D term plus a linear and a quadratic term in z).
* All fits are computed in voxel units relative to the ellipsoid's seed voxel, so shifting the
  occupancy by whole voxels shifts the result exactly (no float drift from large coordinates).

References:
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §5 (algorithm), §6 (parameters:
    minimum ellipsoid size 15 voxels, accepted empty-voxel rate 0.3).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage

from vgd_ros.core.types import DecompositionResult, Ellipsoid, GridGeometry, Joint, OccupancyGrid

__all__ = [
    "DecompositionParams",
    "correct_axes",
    "decompose",
    "ellipsoid_empty_ratio",
    "ellipsoid_mask",
    "find_joints",
    "fit_ellipsoid",
]

# Tolerance of the inside test q <= 1: a voxel centre lying exactly on the surface (common for
# axis-aligned shapes with integer semi-axes) must not flip in or out with rounding.
_INSIDE_EPS = 1e-9

# Cell states of the decomposer's state array (see _Decomposer._enclosed).
_EMPTY, _ASSIGNED, _FREE = 0, 1, 2


@dataclass(frozen=True)
class DecompositionParams:
    """Every parameter of the Volume Geometric Decomposition.

    Lengths are in voxels (multiplied by the grid resolution where metres are needed), so the
    same parameters work at any grid resolution, as the paper's voxel counts do.

    Attributes:
        connectivity: neighbourhood of the BFS searches (connected components, ellipsoid
            expansion) and of the joint contacts: 6, 18 or 26. Default 26. Paper silent: our
            choice because a 26-connected BFS keeps one-voxel-thin limbs joined to the body.
        min_voxels: minimum number of occupied voxels an ellipsoid must enclose to be accepted as
            a part (step d). Default 15 (paper §6).
        max_empty_ratio: largest accepted fraction of the grid cells inside an ellipsoid that are
            not occupied by any object; an expansion step that exceeds it ends the expansion and
            the last valid ellipsoid is kept (step c). Default 0.3 (paper §6).
        patience: expansion steps without growth after which the expansion stops (step c).
            Default 3. Paper silent ("a certain number of iterations"): our choice because once
            the BFS has exhausted the reachable voxels a step can still grow the ellipsoid only
            by moving its centre, which settles within a couple of steps.
        sigma_scale: semi-axis length of the covariance fit (step c.1) is
            ``sigma_scale * sqrt(eigenvalue)``, in voxels. Default sqrt(5) ≈ 2.236. Paper: "the
            eigenvalues correspond to the modules of these axes", which is dimensionally a
            variance; sqrt(5 λ) is the semi-axis of a uniform solid ellipsoid of variance λ. Used
            to decide which axes are too short (step c.2); the final lengths come from eq. (1).
        min_semi_axis: minimal semi-axis length, voxels (step c.2 threshold and lower bound of
            every final semi-axis). Default 0.5. Paper silent: our choice because 0.5 voxel is
            the inscribed radius of one voxel, so a one-voxel-thick layer is "short" across its
            thickness (its covariance there is 0) while a two-voxel layer (sqrt(5 · 0.25) ≈ 1.1)
            is not, and a lone voxel's ellipsoid contains exactly that voxel.
        extent_padding: added to each half extent of eq. (1), voxels. Default 0.5. Paper: the
            semi-axis is half the extent of the voxel *centres*; a voxel is a cube, so the solid
            reaches half a voxel further on each side, and without it a single voxel layer would
            have a zero semi-axis.
        mode_tie_break: which of several equally frequent coordinates is the per-axis mode of a
            component (step b): ``"lowest"``, ``"middle"`` (the median of the tied values,
            rounding down) or ``"highest"``. Default ``"middle"``. Paper silent: our choice
            because box-like components have flat histograms and the paper chose the mode to
            keep the seed away from the borders, which "lowest" would defeat.
        center: centre of the adjusted ellipsoid of eq. (1)-(2): ``"extent"`` (midpoint of the
            voxels' extent along each principal axis) or ``"mean"`` (the voxels' mean, step c.1).
            Default ``"extent"``. Paper silent: eq. (1) only changes the axes' lengths; we centre
            them on the extent because half-extent semi-axes around the mean leave the far side
            of an asymmetric voxel set outside the ellipsoid.
    """

    connectivity: int = 26
    min_voxels: int = 15
    max_empty_ratio: float = 0.3
    patience: int = 3
    sigma_scale: float = float(np.sqrt(5.0))
    min_semi_axis: float = 0.5
    extent_padding: float = 0.5
    mode_tie_break: Literal["lowest", "middle", "highest"] = "middle"
    center: Literal["extent", "mean"] = "extent"

    def __post_init__(self) -> None:
        if self.connectivity not in (6, 18, 26):
            raise ValueError(f"connectivity must be 6, 18 or 26, got {self.connectivity!r}")
        if int(self.min_voxels) != self.min_voxels or self.min_voxels < 1:
            raise ValueError(f"min_voxels must be an integer >= 1, got {self.min_voxels!r}")
        if not 0.0 <= self.max_empty_ratio <= 1.0:
            raise ValueError(f"max_empty_ratio must be in [0, 1], got {self.max_empty_ratio!r}")
        if int(self.patience) != self.patience or self.patience < 1:
            raise ValueError(f"patience must be an integer >= 1, got {self.patience!r}")
        if not self.sigma_scale > 0:
            raise ValueError(f"sigma_scale must be > 0, got {self.sigma_scale!r}")
        if not self.min_semi_axis > 0:
            raise ValueError(f"min_semi_axis must be > 0, got {self.min_semi_axis!r}")
        if not self.extent_padding >= 0:
            raise ValueError(f"extent_padding must be >= 0, got {self.extent_padding!r}")
        if self.mode_tie_break not in ("lowest", "middle", "highest"):
            raise ValueError(
                "mode_tie_break must be 'lowest', 'middle' or 'highest', "
                f"got {self.mode_tie_break!r}"
            )
        if self.center not in ("extent", "mean"):
            raise ValueError(f"center must be 'extent' or 'mean', got {self.center!r}")


def _offsets(connectivity: int) -> np.ndarray:
    """(K, 3) integer neighbour offsets of the given connectivity (the origin excluded)."""
    d = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    order = np.abs(d).sum(axis=1)
    max_order = {6: 1, 18: 2, 26: 3}[connectivity]
    return d[(order >= 1) & (order <= max_order)]


def _structure(connectivity: int) -> np.ndarray:
    return ndimage.generate_binary_structure(3, {6: 1, 18: 2, 26: 3}[connectivity])


# The 3-vector helpers below work on Python floats: on three components they are ~20x faster
# than numpy calls, and the expansion calls them several times per BFS level.
Vec = list[float]


def _cross(a: Vec, b: Vec) -> Vec:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(v: Vec) -> Vec:
    """``v`` normalised, signed so that its largest-magnitude component is positive (the first
    on ties): a deterministic sign for eigenvector directions."""
    norm = _dot(v, v) ** 0.5
    big = max(range(3), key=lambda i: abs(v[i]))
    if v[big] < 0:
        norm = -norm
    return [v[0] / norm, v[1] / norm, v[2] / norm]


def _unique(values: np.ndarray) -> np.ndarray:
    """Sorted unique values of a 1-D int array (sort-based: several times faster than the
    hash-based ``np.unique`` of numpy 2.x on the small arrays of a BFS level)."""
    v = np.sort(values)
    keep = np.empty(len(v), dtype=bool)
    keep[:1] = True
    np.not_equal(v[1:], v[:-1], out=keep[1:])
    return v[keep]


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
    dirs = np.asarray(directions, dtype=float).tolist()
    lens = np.asarray(lengths, dtype=float).tolist()
    short = [v < min_length for v in lens]
    out_len = np.array([min_length if sh else v for v, sh in zip(lens, short, strict=True)])
    n_short = sum(short)
    if n_short == 3:
        # Case 1 of the paper: no direction is known, a standard minimal ellipsoid (a sphere).
        return np.eye(3), out_len
    a = _unit(dirs[0])
    if n_short == 2:
        # Case 2: only A is known; n is "an arbitrary vector not collinear with A" — the world
        # axis least aligned with A, so the cross product is well conditioned.
        n = [0.0, 0.0, 0.0]
        n[min(range(3), key=lambda i: abs(a[i]))] = 1.0
        b = _cross(a, n)
    else:
        # Case 3 (one short axis) and the valid case: A and B are known (B re-orthogonalised
        # against A to remove rounding).
        k = _dot(a, dirs[1])
        b = [dirs[1][i] - k * a[i] for i in range(3)]
    b = _unit(b)
    return np.array([a, b, _cross(a, b)]), out_len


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
    rel = (pts - ref).T
    center, dirs, semi = _fit(rel, rel.sum(axis=1), rel @ rel.T, params)
    return center + ref, dirs, semi


def _fit(
    pts: np.ndarray, s1: np.ndarray, s2: np.ndarray, params: DecompositionParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_ellipsoid` on (3, N) points given their sum (3,) and moment matrix (3, 3)
    (the expansion keeps these as running sums, exact for integer voxel coordinates)."""
    n = pts.shape[1]
    mean = s1 / n
    # c.1: mean and covariance, SVD -> axis directions (rows of Vt, descending singular values).
    cov = s2 / n - np.outer(mean, mean)
    _, s, vt = np.linalg.svd(cov)
    lengths = params.sigma_scale * np.sqrt(np.maximum(s, 0.0))
    # c.2: replace the axes shorter than the minimum.
    dirs, _ = correct_axes(vt, lengths, params.min_semi_axis)
    # Eq. (1): rotate the voxels into the principal frame; semi-axis = half the extent (plus half
    # a voxel, see extent_padding). Eq. (2): the directions are kept, only the lengths change.
    proj = dirs @ pts
    lo = (proj.min(axis=1) - dirs @ mean).tolist()
    hi = (proj.max(axis=1) - dirs @ mean).tolist()
    pad, floor = params.extent_padding, params.min_semi_axis
    semi = [max((b - a) / 2.0 + pad, floor) for a, b in zip(lo, hi, strict=True)]
    if params.center == "extent":
        mid = [(b + a) / 2.0 for a, b in zip(lo, hi, strict=True)]
        mean = mean + np.array(mid) @ dirs
    # The new lengths may reorder the axes: keep "longest first" and a right-handed frame.
    order = sorted(range(3), key=lambda i: -semi[i])  # stable
    rows = dirs.tolist()
    rows = [rows[i] for i in order]
    if _dot(_cross(rows[0], rows[1]), rows[2]) < 0:
        rows[2] = [-v for v in rows[2]]
    return mean, np.array(rows), np.array([semi[i] for i in order])


def _box_quadratic(
    center: np.ndarray, dirs: np.ndarray, semi: np.ndarray
) -> tuple[np.ndarray, list[list[float]]]:
    """Integer bounding box ``[lo, hi]`` (2, 3), inclusive, of an ellipsoid, and its
    quadratic-form matrix M (nested lists) such that a point p is inside when
    (p - c)ᵀ M (p - c) <= 1. Python floats: this runs once per BFS level."""
    d = np.asarray(dirs, dtype=float).tolist()
    sv = np.asarray(semi, dtype=float).tolist()
    ctr = np.asarray(center, dtype=float).tolist()
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = d  # rows: the three axis directions
    wa, wb, wc = (1.0 / (v * v) for v in sv)
    m = [
        [
            a0 * a0 * wa + b0 * b0 * wb + c0 * c0 * wc,
            a0 * a1 * wa + b0 * b1 * wb + c0 * c1 * wc,
            a0 * a2 * wa + b0 * b2 * wb + c0 * c2 * wc,
        ],
        [
            0.0,
            a1 * a1 * wa + b1 * b1 * wb + c1 * c1 * wc,
            a1 * a2 * wa + b1 * b2 * wb + c1 * c2 * wc,
        ],
        [0.0, 0.0, a2 * a2 * wa + b2 * b2 * wb + c2 * c2 * wc],
    ]
    m[1][0], m[2][0], m[2][1] = m[0][1], m[0][2], m[1][2]
    sa, sb, sc = (v * v for v in sv)
    half = [
        math.sqrt(a0 * a0 * sa + b0 * b0 * sb + c0 * c0 * sc),
        math.sqrt(a1 * a1 * sa + b1 * b1 * sb + c1 * c1 * sc),
        math.sqrt(a2 * a2 * sa + b2 * b2 * sb + c2 * c2 * sc),
    ]
    lo = [math.floor(ctr[i] - half[i]) for i in range(3)]
    hi = [math.ceil(ctr[i] + half[i]) for i in range(3)]
    return np.array([lo, hi], dtype=np.int64), m


def _inside_box(
    lo: np.ndarray, hi: np.ndarray, center: np.ndarray, m: list[list[float]]
) -> np.ndarray:
    """Boolean mask over the integer box [lo, hi] of the lattice points inside the ellipsoid
    (p - c)ᵀ M (p - c) <= 1 (+ a 1e-9 tolerance)."""
    dx = (np.arange(lo[0], hi[0] + 1) - center[0])[:, None, None]
    dy = (np.arange(lo[1], hi[1] + 1) - center[1])[None, :, None]
    dz = (np.arange(lo[2], hi[2] + 1) - center[2])[None, None, :]
    # Separable evaluation: only the last three operations run over the whole box.
    q_xy = m[0][0] * dx * dx + m[1][1] * dy * dy + (2.0 * m[0][1]) * dx * dy - 1.0
    lin = (2.0 * m[0][2]) * dx + (2.0 * m[1][2]) * dy
    return q_xy + dz * (lin + m[2][2] * dz) <= _INSIDE_EPS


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
    res = geometry.resolution
    center = (np.asarray(ellipsoid.center, float) - np.asarray(geometry.origin, float)) / res
    (lo, hi), m = _box_quadratic(center, ellipsoid.rotation.T, ellipsoid.semi_axes / res)
    out = np.zeros(geometry.shape, dtype=bool)
    clipped = _clipped(lo, hi, geometry.shape)
    if clipped is not None:
        sub, box = clipped
        out[box] = _inside_box(lo, hi, center, m)[sub]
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
    res = geometry.resolution
    center = (np.asarray(ellipsoid.center, float) - np.asarray(geometry.origin, float)) / res
    (lo, hi), m = _box_quadratic(center, ellipsoid.rotation.T, ellipsoid.semi_axes / res)
    inside = _inside_box(lo, hi, center, m)
    n_inside = int(np.count_nonzero(inside))
    clipped = _clipped(lo, hi, geometry.shape)
    if n_inside == 0 or clipped is None:
        return 1.0
    sub, box = clipped
    n_occ = int(np.count_nonzero(inside[sub] & np.asarray(occupied)[box]))
    return (n_inside - n_occ) / n_inside


def find_joints(
    labels: np.ndarray,
    ellipsoids: tuple[Ellipsoid, ...],
    geometry: GridGeometry,
    connectivity: int = 26,
) -> tuple[Joint, ...]:
    """Joints between ellipsoids whose voxels are neighbours (Simas et al. 2013, §4).

    Args:
        labels: int array of shape ``geometry.shape``, ellipsoid id per voxel, -1 for none.
        ellipsoids: the ellipsoids the ids refer to (for the centres).
        geometry: the grid.
        connectivity: 6, 18 or 26 — which voxel pairs count as neighbours.

    Returns:
        One joint per pair of ellipsoids with at least one neighbouring voxel pair, sorted by
        ``(ellipsoid_a, ellipsoid_b)``; position = mean of the contact pairs' midpoints (metres),
        ``v1``/``v2`` = centres of a/b minus the position.

    References:
        Simas et al. 2013, §4 ("connection is established between ellipsoids that enclose
        neighbor voxels") and Figure 1b.
    """
    if connectivity not in (6, 18, 26):
        raise ValueError(f"connectivity must be 6, 18 or 26, got {connectivity!r}")
    labels = np.asarray(labels)
    assigned = labels >= 0
    if not assigned.any():
        return ()
    # Work on the bounding box of the labelled voxels, padded so neighbours stay in range.
    spans = [np.flatnonzero(assigned.any(axis=ax)) for ax in ((1, 2), (0, 2), (0, 1))]
    start = np.array([sp[0] for sp in spans])
    box = tuple(slice(sp[0], sp[-1] + 1) for sp in spans)
    lab = np.pad(labels[box], 1, constant_values=-1)
    flat = lab.reshape(-1)
    return _joints(
        flat, np.flatnonzero(flat >= 0), lab.shape, start - 1, ellipsoids, geometry, connectivity
    )


def _joints(
    flat_labels: np.ndarray,
    idx: np.ndarray,
    shape: tuple[int, ...],
    offset: np.ndarray,
    ellipsoids: tuple[Ellipsoid, ...],
    geometry: GridGeometry,
    connectivity: int,
) -> tuple[Joint, ...]:
    """:func:`find_joints` on C-order flat labels of an array of ``shape`` whose border is
    unlabelled; ``idx`` = flat indices of the labelled voxels, ``offset`` = grid index of the
    array's voxel (0, 0, 0)."""
    n = len(ellipsoids)
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
    offs = _offsets(connectivity)
    # Half of the neighbourhood (lexicographically positive offsets) visits each pair once.
    offs = offs[[tuple(o) > (0, 0, 0) for o in offs]]
    # One gather over the labelled voxels.
    la = flat_labels[idx][:, None]
    lb = flat_labels[idx[:, None] + (offs @ strides)[None, :]]
    hit_v, hit_o = np.nonzero((lb >= 0) & (lb != la))
    if hit_v.size == 0:
        return ()
    la, lb = la[hit_v, 0].astype(np.int64), lb[hit_v, hit_o].astype(np.int64)
    key = np.minimum(la, lb) * n + np.maximum(la, lb)
    xyz = np.array(np.unravel_index(idx[hit_v], shape)).T + offset
    mid = xyz + offs[hit_o] / 2.0
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inv, mid)
    joints = []
    for j, (k, cnt) in enumerate(zip(uniq, counts, strict=True)):
        ea, eb = divmod(int(k), n)
        pos = geometry.centers((sums[j] / cnt)[None])[0]
        joints.append(
            Joint(
                id=j,
                ellipsoid_a=ea,
                ellipsoid_b=eb,
                position=pos,
                v1=np.asarray(ellipsoids[ea].center) - pos,
                v2=np.asarray(ellipsoids[eb].center) - pos,
                n_contacts=int(cnt),
            )
        )
    return tuple(joints)


class _Decomposer:
    """State of one decomposition over the padded, C-order-flattened grid."""

    def __init__(self, occupied: np.ndarray, params: DecompositionParams) -> None:
        self.p = params
        # The ellipsoid of a lone voxel (step c.2 case 1, then eq. (1)), centred on the voxel.
        self.unit_fit = _fit(np.zeros((3, 1)), np.zeros(3), np.zeros((3, 3)), params)
        (lo, hi), m = _box_quadratic(*self.unit_fit)
        unit = np.argwhere(_inside_box(lo, hi, self.unit_fit[0], m)) + lo
        # Padding: one voxel for the neighbour offsets, and enough for the lone-voxel ellipsoid.
        self.pad = int(max(1, np.abs(unit).max()))
        occ = np.pad(occupied, self.pad)
        self.shape = occ.shape
        self.strides = np.array([occ.shape[1] * occ.shape[2], occ.shape[2], 1], dtype=np.int64)
        self.empty = ~occ.reshape(-1)
        self.struct = _structure(params.connectivity)
        self.offs = _offsets(params.connectivity) @ self.strides
        self.unit_cells = unit @ self.strides
        obj3, n_obj = ndimage.label(occ, structure=self.struct)
        self.obj = obj3.reshape(-1)
        # Flat indices of the occupied voxels, raster order (the arrays are mostly empty).
        self.occupied_idx = np.flatnonzero(occ)
        # Cell states: empty, occupied and assigned, or free (occupied and not yet assigned:
        # the voxels a BFS may traverse and an ellipsoid may take).
        self.state3 = np.where(occ, _FREE, _EMPTY).astype(np.uint8)
        self.state = self.state3.reshape(-1)
        # Free voxels left in each object: an object with fewer than min_voxels of them cannot
        # yield an accepted ellipsoid any more, so its components are marked analyzed at once
        # (the same outcome as rejecting their ellipsoids one by one, without the work).
        self.obj_free = np.bincount(self.obj[self.occupied_idx], minlength=n_obj + 1)
        self.labels = np.full(occ.size, -1, dtype=np.int32)
        # Step a's components: occupied voxels neither assigned nor analyzed, one id per
        # component (0 elsewhere); a heap orders them by their first voxel in raster order.
        # Before any ellipsoid they are the objects themselves.
        self.comp3 = obj3.copy()
        self.comp = self.comp3.reshape(-1)
        self.slices: dict[int, tuple[slice, ...]] = {}
        self.heap: list[tuple[int, int]] = []
        self._register(self.comp3, n_obj, np.zeros(3, dtype=np.int64), 0, self.occupied_idx)
        self.next_comp = n_obj + 1
        # Per-attempt marks (an int stamp avoids clearing arrays between attempts).
        self.in_v = np.zeros(occ.size, dtype=np.int32)
        # BFS visit stamps; voxels that are not free carry the maximum so that one comparison
        # (mark < current BFS id) tests "free and not yet visited".
        self.bfs_mark = np.where(occ.reshape(-1), 0, np.iinfo(np.int32).max).astype(np.int32)
        self.attempt = 0
        self.bfs_id = 0

    # -- step a: connected components ------------------------------------------------------

    def _register(
        self,
        lab: np.ndarray,
        n: int,
        start: np.ndarray,
        base: int,
        nz: np.ndarray | None = None,
    ) -> None:
        """Record the bounding boxes of components ``1..n`` of ``lab`` (a sub-box of the
        padded grid starting at ``start``; global id = ``base`` + local id) and push them.
        ``nz``: the flat indices of ``lab``'s labelled voxels, if known."""
        if n == 0:
            return
        flat_lab = lab.ravel()
        if nz is None:
            nz = np.flatnonzero(flat_lab)
        # First occurrence in the sub-box's C order is the first in the grid's raster order.
        ids, first = np.unique(flat_lab[nz], return_index=True)
        first_flat = (np.array(np.unravel_index(nz[first], lab.shape)).T + start) @ self.strides
        for k, sl in enumerate(ndimage.find_objects(lab)):
            if sl is not None:
                self.slices[base + k + 1] = tuple(
                    slice(s.start + o, s.stop + o) for s, o in zip(sl, start, strict=True)
                )
        for local_id, ff in zip(ids, first_flat, strict=True):
            heapq.heappush(self.heap, (int(ff), base + int(local_id)))

    def _retire(self, voxels: np.ndarray) -> None:
        """Remove voxels from the seedable set and relabel the components they split."""
        touched = _unique(self.comp[voxels])
        self.comp[voxels] = 0
        for cid in touched[touched > 0]:
            box = self.slices.pop(int(cid))
            sub = self.comp3[box]
            mask = sub == cid
            lab, n = ndimage.label(mask, structure=self.struct)
            sub[mask] = lab[mask] + (self.next_comp - 1)
            start = np.array([s.start for s in box], dtype=np.int64)
            self._register(lab, n, start, self.next_comp - 1)
            self.next_comp += n

    # -- step b: seed voxel ----------------------------------------------------------------

    def _mode(self, values: np.ndarray) -> int:
        counts = np.bincount(values)
        tied = np.flatnonzero(counts == counts.max())
        pick = {"lowest": 0, "middle": (len(tied) - 1) // 2, "highest": len(tied) - 1}
        return int(tied[pick[self.p.mode_tie_break]])

    def _component(self, cid: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) padded coordinates of a component's voxels in raster order, and their flat
        indices."""
        box = self.slices[cid]
        start = np.array([s.start for s in box], dtype=np.int64)
        xyz = np.argwhere(self.comp3[box] == cid) + start
        return xyz, xyz @ self.strides

    def _seed(self, xyz: np.ndarray, flat: np.ndarray) -> int:
        # Step b: the mode of the voxel positions, computed separately per axis (footnote 1),
        # then the component voxel nearest to it.
        lo = xyz.min(axis=0)
        mode = np.array([self._mode(xyz[:, k] - lo[k]) for k in range(3)]) + lo
        d2 = ((xyz - mode) ** 2).sum(axis=1)
        # Voxels are in raster order, so argmin's first minimum is the lowest index.
        return int(flat[np.argmin(d2)])

    # -- step c: expansion -----------------------------------------------------------------

    def _bfs_ball(self, center: int, level: int, state: dict) -> np.ndarray:
        """Free voxels within ``level`` BFS steps of ``center`` that the last call did not
        return for the same centre (all of them when the centre changed)."""
        new = []
        if state.get("center") != center:
            self.bfs_id += 1
            self.bfs_mark[center] = self.bfs_id
            state.update(center=center, level=0, frontier=np.array([center], dtype=np.int64))
            new.append(state["frontier"])
        frontier = state["frontier"]
        while state["level"] < level and frontier.size:
            nb = (frontier[:, None] + self.offs[None, :]).ravel()
            nb = nb[self.bfs_mark[nb] < self.bfs_id]
            frontier = _unique(nb)
            self.bfs_mark[frontier] = self.bfs_id
            new.append(frontier)
            state["level"] += 1
        state["frontier"] = frontier
        return np.concatenate(new) if new else frontier

    def _enclosed(
        self, fit: tuple[np.ndarray, np.ndarray, np.ndarray], seed_xyz: np.ndarray, group: int
    ) -> tuple[float, np.ndarray]:
        """Empty ratio of a fitted ellipsoid (seed-relative coordinates) and the free voxels of
        object ``group`` it encloses (flat indices, raster order). Cells outside the grid count
        as empty: nothing observed there supports the ellipsoid."""
        (lo, hi), m = _box_quadratic(*fit)
        inside = _inside_box(lo, hi, fit[0], m)
        n_inside = int(np.count_nonzero(inside))
        lo_g = lo + seed_xyz
        clipped = _clipped(lo_g, hi + seed_xyz, self.shape)
        if n_inside == 0 or clipped is None:
            return 1.0, np.zeros(0, dtype=np.int64)
        sub, box = clipped
        # One pass over the box: the positions of the cells inside, then their states.
        pos = np.flatnonzero(inside[sub])
        state = self.state3[box].reshape(-1)[pos] if pos.size else pos
        n_empty = n_inside - int(np.count_nonzero(state))
        pos = pos[state == _FREE]
        shape = tuple(b.stop - b.start for b in box)
        local = np.array(np.unravel_index(pos, shape)).T + [b.start for b in box]
        flat = local @ self.strides
        flat = flat[self.obj[flat] == group]
        return n_empty / n_inside, flat

    def _grow(self, seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...], float]:
        """Expand an ellipsoid from ``seed`` (step c). Returns the voxels it was fitted to and
        the free voxels it encloses (flat indices), its ``(center, directions, semi_axes)`` in
        padded voxel coordinates, and its empty ratio."""
        p = self.p
        self.attempt += 1
        stamp = self.attempt
        group = self.obj[seed]
        seed_xyz = np.array(np.unravel_index(seed, self.shape), dtype=np.int64)
        cap = int(self.obj_free[group])
        v_flat = np.empty(cap, dtype=np.int64)
        v_xyz = np.empty((3, cap))  # voxel units, relative to the seed
        v_flat[0], v_xyz[:, 0] = seed, 0.0
        self.in_v[seed] = stamp
        n = 1
        # Running sums of the coordinates and their products (exact: small integers).
        s1, s2 = np.zeros(3), np.zeros((3, 3))

        def add(flat: np.ndarray) -> None:
            nonlocal n, s1, s2
            flat = flat[self.in_v[flat] != stamp]
            self.in_v[flat] = stamp
            k = len(flat)
            xyz = np.array(np.unravel_index(flat, self.shape), dtype=float) - seed_xyz[:, None]
            v_flat[n : n + k] = flat
            v_xyz[:, n : n + k] = xyz
            s1 = s1 + xyz.sum(axis=1)
            s2 = s2 + xyz @ xyz.T
            n += k

        # The seed alone is the fallback state should the very first expansion be invalid.
        cells = seed + self.unit_cells
        enclosed = cells[(self.state[cells] == _FREE) & (self.obj[cells] == group)]
        best = (n, self.unit_fit, np.count_nonzero(self.empty[cells]) / len(cells), enclosed)
        bfs_state: dict = {}
        center_voxel, level, stall = seed, 0, 0
        fit_n = 1  # size of the voxel set the last fit was computed on
        while True:
            # c: add one more BFS level around the current search centre.
            level += 1
            add(self._bfs_ball(center_voxel, level, bfs_state))
            # c.1, c.2, eq. (1)-(2): refit the ellipsoid to every voxel added so far (the same
            # voxels give the same ellipsoid: reuse it).
            if n == fit_n:
                _, fit, ratio, enclosed = best
            else:
                fit_n = n
                fit = _fit(v_xyz[:, :n], s1, s2, p)
                ratio, enclosed = self._enclosed(fit, seed_xyz, group)
            # c: an ellipsoid whose empty-voxel rate exceeds the threshold is invalid; the
            # expansion ends and the last valid state is kept (voxels are appended in order,
            # so truncating the list restores it).
            if ratio > p.max_empty_ratio:
                n = best[0]
                break
            # c: associate every occupied voxel of this object inside the shape that no
            # ellipsoid has taken yet.
            add(enclosed)
            stall = stall + 1 if n == best[0] else 0
            best = (n, fit, ratio, enclosed)
            if stall >= p.patience:
                break
            # c: move the search centre to the ellipsoid's voxel nearest to its new centre
            # (the lowest index on ties), "a position more favorable to their growth".
            d = v_xyz[:, :n] - fit[0][:, None]
            d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
            moved_to = int(v_flat[:n][d2 == d2.min()].min())
            # A fixed point (no growth, same centre, BFS exhausted) would repeat itself until
            # the patience runs out: stop now, with the same result.
            if stall and moved_to == center_voxel and bfs_state["frontier"].size == 0:
                break
            center_voxel = moved_to
        center, dirs, semi = best[1]
        return v_flat[:n].copy(), best[3], (center + seed_xyz, dirs, semi), best[2]

    # -- the whole loop --------------------------------------------------------------------

    def run(self) -> list[tuple[int, tuple[np.ndarray, ...], int, float]]:
        """Decompose; returns ``(object, (center, directions, semi_axes), n_voxels,
        empty_ratio)`` per accepted ellipsoid (padded voxel coordinates) and fills
        ``self.labels``."""
        out = []
        # "The process is repeated until all voxels have been analyzed" (Algorithm 1).
        while self.heap:
            first, cid = heapq.heappop(self.heap)
            if cid not in self.slices:
                continue  # split or consumed after it was pushed
            group = self.obj[first]
            xyz, flat = self._component(cid)
            if self.obj_free[group] < self.p.min_voxels:
                self._retire(flat)
                continue
            support, voxels, fit, ratio = self._grow(self._seed(xyz, flat))
            # Step d: accepted if it encloses at least min_voxels occupied voxels, which become
            # assigned; otherwise they are only marked analyzed (they never seed again).
            if len(voxels) >= self.p.min_voxels:
                self.labels[voxels] = len(out)
                self.state[voxels] = _ASSIGNED
                self.bfs_mark[voxels] = np.iinfo(np.int32).max
                self.obj_free[group] -= len(voxels)
                out.append((int(group), fit, len(voxels), ratio))
                self._retire(voxels)
            else:
                self._retire(support)
        return out


def decompose(
    grid: OccupancyGrid, params: DecompositionParams | None = None
) -> DecompositionResult:
    """Decompose the occupied voxels of a grid into ellipsoids and joints (VGD).

    Args:
        grid: occupancy grid; voxels with ``probability >= threshold`` are occupied.
        params: algorithm parameters (defaults: :class:`DecompositionParams`).

    Returns:
        The accepted ellipsoids (ids in order of acceptance; centres and axes in metres, world
        frame; ``group`` = index of the object, i.e. the connected component of the whole
        occupancy, numbered 0.. in order of first appearance), the joints between them and the
        (nx, ny, nz) int32 label array (ellipsoid id per voxel, -1 for none). Deterministic.

    Raises:
        ValueError: if the probability array is not 3-D or does not match the geometry.

    References:
        Simas et al. 2013, §5 (Algorithm 1, steps a-d) and §4 (joints); DESIGN §4.2.
    """
    params = DecompositionParams() if params is None else params
    geometry = grid.geometry
    prob = np.asarray(grid.probability)
    if prob.ndim != 3 or tuple(prob.shape) != tuple(geometry.shape):
        raise ValueError(
            f"grid.probability must have shape geometry.shape={tuple(geometry.shape)!r}, "
            f"got {prob.shape!r}"
        )
    occupied = grid.occupied
    labels = np.full(geometry.shape, -1, dtype=np.int32)
    if not occupied.any():
        return DecompositionResult(grid.stamp_ns, geometry, (), (), labels)
    # Work on the occupied bounding box only: cells outside it are empty, as are cells outside
    # the grid, so the result is the same and the cost follows the object, not the grid.
    spans = [np.flatnonzero(occupied.any(axis=ax)) for ax in ((1, 2), (0, 2), (0, 1))]
    lo = np.array([s[0] for s in spans])
    hi = np.array([s[-1] for s in spans])
    box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
    dec = _Decomposer(occupied[box], params)
    found = dec.run()
    inner = tuple(slice(dec.pad, n - dec.pad) for n in dec.shape)
    labels[box] = dec.labels.reshape(dec.shape)[inner]
    res = float(geometry.resolution)
    groups: dict[int, int] = {}
    ellipsoids = []
    for eid, (obj, (center, dirs, semi), n_vox, ratio) in enumerate(found):
        ellipsoids.append(
            Ellipsoid(
                id=eid,
                center=geometry.centers((center - dec.pad + lo)[None])[0],  # undo pad and crop
                axes=dirs * (semi * res)[:, None],
                n_voxels=n_vox,
                empty_ratio=ratio,
                group=groups.setdefault(obj, len(groups)),
            )
        )
    ell = tuple(ellipsoids)
    assigned = np.flatnonzero(dec.labels >= 0)
    joints = _joints(
        dec.labels, assigned, dec.shape, lo - dec.pad, ell, geometry, params.connectivity
    )
    return DecompositionResult(
        stamp_ns=grid.stamp_ns, geometry=geometry, ellipsoids=ell, joints=joints, labels=labels
    )
