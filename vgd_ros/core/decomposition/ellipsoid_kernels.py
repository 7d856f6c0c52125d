"""Compiled kernels of one ellipsoid in the Volume Geometric Decomposition (numba).

The objects an ellipsoid may grow in (the labelling of the occupied cells), its fit (c.1, c.2),
the inside tests of eq. (1)-(2) and an ellipsoid's bounding box and quadratic form, the expansion
with its refits and stop rules (step c), the refits and empty ratio of the passes after it, the
count of voxels an ellipsoid encloses and the choice of ``absorb_slivers``' union. The
search for a component and its seed, and the loops over labels, are in
:mod:`vgd_ros.core.decomposition.label_kernels`; :mod:`vgd_ros.core.decomposition.vgd` keeps the
algorithm's outer structure in numpy. In numpy these loops cost a dozen small array calls per BFS
level or per pair, and per-call overhead dominated the decomposition; compiled, the cost follows
the voxels.

The grids the kernels work on are the decomposer's: cropped to the occupied box, padded with
empty voxels and flattened in C order, so a voxel's neighbours are ``flat + offset`` with no
bounds checks (the padding is at least one voxel and covers the lone-voxel ellipsoid).

Floating point: no ``fastmath``, so LLVM neither reassociates nor fuses multiply-adds; every
expression is evaluated in the order written, which makes the results bit-reproducible for a
given machine and LAPACK build. The singular value decomposition is LAPACK's ``gesdd``, the
routine ``numpy.linalg.svd`` calls, whose OpenBLAS kernels are chosen per CPU: on another CPU an
axis may differ in its last bits (2e-16 measured; the labels the same).

Compiled code is cached next to this file (``cache=True``), so only the first process after a
change pays the compile time. Numba's cache is keyed on the file of the compiled function only:
no kernel here calls a kernel or reads a constant of another module, so an edit anywhere still
recompiles what it changes.

References:
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §5.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "ASSIGNED",
    "EMPTY",
    "FREE",
    "INSIDE_EPS",
    "best_union",
    "box_quadratic",
    "correct_axes",
    "count_inside",
    "empty_ratio",
    "enclosing_scale",
    "fit",
    "grow",
    "inside_box",
    "label_objects",
    "refit_enclosing",
]

# Cell states of the decomposer's state array: empty, occupied and assigned to an ellipsoid, or
# free (occupied and not yet assigned: the voxels a BFS may traverse and an ellipsoid may take).
EMPTY, ASSIGNED, FREE = 0, 1, 2

# Tolerance of the inside test q <= 1: a voxel centre lying exactly on the surface (common for
# axis-aligned shapes with integer semi-axes) must not flip in or out with rounding.
INSIDE_EPS = 1e-9

# Squared distances (voxels²) closer than this to the nearest are ties in the centre move of
# step c: far above the rounding of a computed centre, far below any real lattice difference.
CENTER_TIE_EPS = 1e-9


@numba.njit(cache=True)
def _unit(v: np.ndarray) -> np.ndarray:
    """``v`` normalised, signed so that its largest-magnitude component is positive (the first
    on ties): a deterministic sign for eigenvector directions."""
    norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    big = 0
    for i in range(1, 3):
        if abs(v[i]) > abs(v[big]):
            big = i
    if v[big] < 0:
        norm = -norm
    return np.array([v[0] / norm, v[1] / norm, v[2] / norm])


@numba.njit(cache=True)
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@numba.njit(cache=True)
def correct_axes(
    directions: np.ndarray, lengths: np.ndarray, min_length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Step c.2: replace the axes shorter than ``min_length`` (see the public
    :func:`vgd_ros.core.decomposition.ellipsoids.correct_axes`)."""
    out_len = np.empty(3)
    n_short = 0
    for i in range(3):
        if lengths[i] < min_length:
            out_len[i] = min_length
            n_short += 1
        else:
            out_len[i] = lengths[i]
    out = np.zeros((3, 3))
    if n_short == 3:
        # Case 1 of the paper: no direction is known, a standard minimal ellipsoid (a sphere).
        for i in range(3):
            out[i, i] = 1.0
        return out, out_len
    a = _unit(directions[0])
    if n_short == 2:
        # Case 2: only A is known; n is "an arbitrary vector not collinear with A" — the world
        # axis least aligned with A, so the cross product is well conditioned.
        least = 0
        for i in range(1, 3):
            if abs(a[i]) < abs(a[least]):
                least = i
        n = np.zeros(3)
        n[least] = 1.0
        b = _cross(a, n)
    else:
        # Case 3 (one short axis) and the valid case: A and B are known (B re-orthogonalised
        # against A to remove rounding).
        d1 = directions[1]
        k = a[0] * d1[0] + a[1] * d1[1] + a[2] * d1[2]
        b = np.array([d1[0] - k * a[0], d1[1] - k * a[1], d1[2] - k * a[2]])
    b = _unit(b)
    out[0] = a
    out[1] = b
    out[2] = _cross(a, b)
    return out, out_len


@numba.njit(cache=True)
def fit(
    pts: np.ndarray,
    n: int,
    s1: np.ndarray,
    s2: np.ndarray,
    sigma_scale: float,
    min_semi_axis: float,
    extent_padding: float,
    center_on_extent: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ellipsoid of the first ``n`` columns of the (3, >= n) voxel coordinates ``pts``, given
    their sum (3,) and moment matrix (3, 3) (the expansion keeps these as running sums, exact for
    integer voxel coordinates). Returns ``(center, directions, semi_axes)``: rows of the (3, 3)
    directions form a right-handed frame, semi-axes longest first (voxels)."""
    mean = s1 / n
    # c.1: mean and covariance, SVD -> axis directions (rows of Vt, descending singular values).
    cov = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            cov[i, j] = s2[i, j] / n - mean[i] * mean[j]
    _, s, vt = np.linalg.svd(cov)
    vt = np.ascontiguousarray(vt)  # LAPACK returns Fortran order; one layout, one compile
    lengths = np.empty(3)
    for i in range(3):
        lengths[i] = sigma_scale * math.sqrt(max(s[i], 0.0))
    # c.2: replace the axes shorter than the minimum.
    dirs, _ = correct_axes(vt, lengths, min_semi_axis)
    # Eq. (1): rotate the voxels into the principal frame; semi-axis = half the extent (plus half
    # a voxel, see extent_padding). Eq. (2): the directions are kept, only the lengths change.
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for j in range(n):
        x, y, z = pts[0, j], pts[1, j], pts[2, j]
        for i in range(3):
            p = dirs[i, 0] * x + dirs[i, 1] * y + dirs[i, 2] * z
            lo[i] = min(lo[i], p)
            hi[i] = max(hi[i], p)
    semi = np.empty(3)
    mid = np.empty(3)
    for i in range(3):
        dm = dirs[i, 0] * mean[0] + dirs[i, 1] * mean[1] + dirs[i, 2] * mean[2]
        a, b = lo[i] - dm, hi[i] - dm
        semi[i] = max((b - a) / 2.0 + extent_padding, min_semi_axis)
        mid[i] = (b + a) / 2.0
    center = mean.copy()
    if center_on_extent:
        for j in range(3):
            center[j] = mean[j] + (mid[0] * dirs[0, j] + mid[1] * dirs[1, j] + mid[2] * dirs[2, j])
    # The new lengths may reorder the axes: keep "longest first" (stable) and a right-handed
    # frame.
    order = np.arange(3)
    for i in range(1, 3):
        k = i
        while k > 0 and semi[order[k]] > semi[order[k - 1]]:
            order[k], order[k - 1] = order[k - 1], order[k]
            k -= 1
    rows = np.empty((3, 3))
    out_semi = np.empty(3)
    for i in range(3):
        rows[i] = dirs[order[i]]
        out_semi[i] = semi[order[i]]
    c = _cross(rows[0], rows[1])
    if c[0] * rows[2, 0] + c[1] * rows[2, 1] + c[2] * rows[2, 2] < 0:
        for j in range(3):
            rows[2, j] = -rows[2, j]
    return center, rows, out_semi


@numba.njit(cache=True)
def box_quadratic(
    center: np.ndarray, dirs: np.ndarray, semi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer bounding box ``lo``, ``hi`` (3,) each, inclusive, of an ellipsoid, and its
    (3, 3) quadratic-form matrix M: a point p is inside when (p - c)ᵀ M (p - c) <= 1."""
    a0, a1, a2 = dirs[0, 0], dirs[0, 1], dirs[0, 2]
    b0, b1, b2 = dirs[1, 0], dirs[1, 1], dirs[1, 2]
    c0, c1, c2 = dirs[2, 0], dirs[2, 1], dirs[2, 2]
    wa = 1.0 / (semi[0] * semi[0])
    wb = 1.0 / (semi[1] * semi[1])
    wc = 1.0 / (semi[2] * semi[2])
    m = np.empty((3, 3))
    m[0, 0] = a0 * a0 * wa + b0 * b0 * wb + c0 * c0 * wc
    m[0, 1] = a0 * a1 * wa + b0 * b1 * wb + c0 * c1 * wc
    m[0, 2] = a0 * a2 * wa + b0 * b2 * wb + c0 * c2 * wc
    m[1, 1] = a1 * a1 * wa + b1 * b1 * wb + c1 * c1 * wc
    m[1, 2] = a1 * a2 * wa + b1 * b2 * wb + c1 * c2 * wc
    m[2, 2] = a2 * a2 * wa + b2 * b2 * wb + c2 * c2 * wc
    m[1, 0], m[2, 0], m[2, 1] = m[0, 1], m[0, 2], m[1, 2]
    sa, sb, sc = semi[0] * semi[0], semi[1] * semi[1], semi[2] * semi[2]
    half = np.array(
        [
            math.sqrt(a0 * a0 * sa + b0 * b0 * sb + c0 * c0 * sc),
            math.sqrt(a1 * a1 * sa + b1 * b1 * sb + c1 * c1 * sc),
            math.sqrt(a2 * a2 * sa + b2 * b2 * sb + c2 * c2 * sc),
        ]
    )
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for i in range(3):
        lo[i] = math.floor(center[i] - half[i])
        hi[i] = math.ceil(center[i] + half[i])
    return lo, hi, m


@numba.njit(cache=True)
def _q_xy(m: np.ndarray, dx: float, dy: float) -> float:
    # The quadratic form is evaluated separably: this part once per (x, y) column, the rest of
    # it per z (see _inside_z).
    return m[0, 0] * dx * dx + m[1, 1] * dy * dy + (2.0 * m[0, 1]) * dx * dy - 1.0


@numba.njit(cache=True)
def _inside_z(m: np.ndarray, q_xy: float, dx: float, dy: float, dz: float) -> bool:
    lin = (2.0 * m[0, 2]) * dx + (2.0 * m[1, 2]) * dy
    return q_xy + dz * (lin + m[2, 2] * dz) <= INSIDE_EPS


# How far above INSIDE_EPS the minimum of the quadratic form along a column must lie for the
# column to hold no inside point: far above the rounding of the form (1e-13 for the boxes here),
# far below the change of the form between lattice points.
_COLUMN_MARGIN = 1e-6


@numba.njit(cache=True)
def _z_span(
    m: np.ndarray, q_xy: float, dx: float, dy: float, center_z: float, z_lo: int, z_hi: int
) -> tuple[int, int]:
    """The lattice z in [z_lo, z_hi] of one (x, y) column that may be inside (p - c)ᵀ M (p - c)
    <= 1: those between the roots of the form along the column, widened by one on each side,
    so that only they are tested with :func:`_inside_z` (a rotated ellipsoid fills a small
    share of its box). Every z the exact test passes lies in it: the roots are off by the
    form's rounding only, a tiny fraction of a voxel. ``(z_lo, z_lo - 1)`` when none can be.
    Worth it in the bisections of the refits (about 15 % of their time), not in a lone call."""
    lin = (2.0 * m[0, 2]) * dx + (2.0 * m[1, 2]) * dy
    a = m[2, 2]
    vertex = -lin / (2.0 * a)  # where the form is smallest along the column, relative to c
    q_min = q_xy - lin * lin / (4.0 * a)
    if q_min > INSIDE_EPS + _COLUMN_MARGIN:
        return z_lo, z_lo - 1
    half = math.sqrt(max(INSIDE_EPS - q_min, 0.0) / a)
    first = max(z_lo, math.floor(center_z + vertex - half) - 1)
    last = min(z_hi, math.ceil(center_z + vertex + half) + 1)
    return first, last


@numba.njit(cache=True)
def inside_box(lo: np.ndarray, hi: np.ndarray, center: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Boolean mask over the integer box [lo, hi] of the lattice points inside the ellipsoid
    (p - c)ᵀ M (p - c) <= 1 (+ INSIDE_EPS)."""
    out = np.zeros((hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1), dtype=np.bool_)
    for i in range(out.shape[0]):
        dx = float(lo[0] + i) - center[0]
        for j in range(out.shape[1]):
            dy = float(lo[1] + j) - center[1]
            q_xy = _q_xy(m, dx, dy)
            for k in range(out.shape[2]):
                out[i, j, k] = _inside_z(m, q_xy, dx, dy, float(lo[2] + k) - center[2])
    return out


@numba.njit(cache=True)
def _enclosed(
    center: np.ndarray,
    dirs: np.ndarray,
    semi: np.ndarray,
    seed_xyz: np.ndarray,
    state: np.ndarray,
    obj: np.ndarray,
    group: int,
    shape: np.ndarray,
    out: np.ndarray,
) -> tuple[float, int]:
    """Empty ratio of a fitted ellipsoid (coordinates relative to ``seed_xyz``) and the free
    voxels of object ``group`` it encloses, written to ``out`` in raster order (their count is
    returned). Cells outside the array count as empty: the array is the occupied box padded
    with empty voxels, and nothing observed outside the grid supports the ellipsoid."""
    lo, hi, m = box_quadratic(center, dirs, semi)
    n_inside = 0
    n_empty = 0
    n_out = 0
    for x in range(lo[0], hi[0] + 1):
        dx = float(x) - center[0]
        gx = x + seed_xyz[0]
        for y in range(lo[1], hi[1] + 1):
            dy = float(y) - center[1]
            gy = y + seed_xyz[1]
            q_xy = _q_xy(m, dx, dy)
            row_in = 0 <= gx < shape[0] and 0 <= gy < shape[1]
            for z in range(lo[2], hi[2] + 1):
                if not _inside_z(m, q_xy, dx, dy, float(z) - center[2]):
                    continue
                n_inside += 1
                gz = z + seed_xyz[2]
                if not (row_in and 0 <= gz < shape[2]):
                    n_empty += 1
                    continue
                flat = (gx * shape[1] + gy) * shape[2] + gz
                cell = state[np.uint64(flat)]
                if cell == EMPTY:
                    n_empty += 1
                elif cell == FREE and obj[np.uint64(flat)] == group:
                    out[n_out] = flat
                    n_out += 1
    if n_inside == 0:
        return 1.0, 0
    return n_empty / n_inside, n_out


@numba.njit(cache=True)
def label_objects(
    state: np.ndarray,
    occupied_idx: np.ndarray,
    offsets: np.ndarray,
    obj: np.ndarray,
    queue: np.ndarray,
) -> int:
    """The objects (connected components of the occupied cells of ``state`` over the neighbour
    ``offsets``) written to ``obj``, zeros on entry: 1.. in the raster order of their first
    voxel, as ``scipy.ndimage.label`` numbers them; empty cells stay 0. ``occupied_idx``: the
    occupied cells' flat indices, ascending; ``queue``: room for as many. Returns their count.
    A BFS over the occupied cells costs their number, the scipy label the whole box."""
    n_obj = 0
    for s in range(occupied_idx.shape[0]):
        first = occupied_idx[s]
        if obj[first] != 0:
            continue
        n_obj += 1
        obj[first] = n_obj
        queue[0] = first
        n, head = 1, 0
        while head < n:
            v = queue[head]
            head += 1
            for k in range(offsets.shape[0]):
                nb = v + offsets[k]
                if obj[np.uint64(nb)] == 0 and state[np.uint64(nb)] != EMPTY:
                    obj[np.uint64(nb)] = n_obj
                    queue[n] = nb
                    n += 1
    return n_obj


@numba.njit(cache=True)
def grow(
    seed: int,
    state: np.ndarray,
    obj: np.ndarray,
    bfs_mark: np.ndarray,
    in_v: np.ndarray,
    counters: np.ndarray,
    offsets: np.ndarray,
    unit_cells: np.ndarray,
    unit_center: np.ndarray,
    unit_dirs: np.ndarray,
    unit_semi: np.ndarray,
    shape: np.ndarray,
    work_idx: np.ndarray,
    work_xyz: np.ndarray,
    max_empty_ratio: float,
    patience: int,
    sigma_scale: float,
    min_semi_axis: float,
    extent_padding: float,
    center_on_extent: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Step c: expand an ellipsoid from ``seed``.

    ``work_idx`` (5, N) int64 and ``work_xyz`` (3, N) float64 are scratch space, N at least
    the number of free voxels of the seed's object (reused across calls: allocating it per
    call costs more than many small expansions); ``counters`` = [attempt stamp, BFS id],
    advanced here (``in_v`` and ``bfs_mark`` hold those stamps); the ``unit_*`` arrays are the
    lone-voxel ellipsoid centred on the origin and its cells as flat offsets. Returns the
    voxels the ellipsoid was fitted to and the free voxels it encloses (flat indices), its
    centre (relative to the array's voxel (0, 0, 0)), directions and semi-axes, and its empty
    ratio.
    """
    counters[0] += 1
    stamp = counters[0]
    group = obj[seed]
    seed_xyz = np.array(
        [seed // (shape[1] * shape[2]), (seed // shape[2]) % shape[1], seed % shape[2]]
    )
    v_flat = work_idx[0]
    v_xyz = work_xyz  # voxel units, relative to the seed
    # Running sums of the coordinates and their products (exact: small integers).
    s1 = np.zeros(3)
    s2 = np.zeros((3, 3))
    v_flat[0] = seed
    v_xyz[:, 0] = 0.0
    in_v[seed] = stamp
    n = 1
    # The enclosed voxels of the current fit and of the best (last valid) state: two buffers
    # that swap roles when a fit becomes the best.
    enc = work_idx[1:3]
    cur, best = 0, 1
    # The seed alone is the fallback state should the very first expansion be invalid.
    n_empty, n_best_enc = 0, 0
    for k in range(unit_cells.shape[0]):
        cell = seed + unit_cells[k]
        if state[cell] == EMPTY:
            n_empty += 1
        elif state[cell] == FREE and obj[cell] == group:
            enc[best, n_best_enc] = cell
            n_best_enc += 1
    best_n, best_ratio = 1, n_empty / unit_cells.shape[0]
    best_center, best_dirs, best_semi = unit_center, unit_dirs, unit_semi
    frontier, next_frontier = work_idx[3], work_idx[4]
    n_front, bfs_center, bfs_level = 0, -1, 0
    center_voxel, level, stall = seed, 0, 0
    fit_n = 1  # size of the voxel set the last fit was computed on
    while True:
        # c: add one more BFS level around the current search centre. Levels are counted from
        # the current centre: a new centre restarts the BFS, which then reaches ``level`` steps
        # from it at once.
        level += 1
        if bfs_center != center_voxel:
            counters[1] += 1
            bfs_center, bfs_level, n_front = center_voxel, 0, 1
            bfs_mark[center_voxel] = counters[1]
            frontier[0] = center_voxel  # already gathered: the seed or a gathered voxel
        bfs_id = counters[1]
        while bfs_level < level and n_front > 0:
            n_next = 0
            for f in range(n_front):
                v = frontier[f]
                for k in range(offsets.shape[0]):
                    nb = v + offsets[k]
                    # An unsigned index skips the wraparound of negative ones (a quarter of
                    # the BFS's time); the padding keeps every neighbour in the array.
                    u = np.uint64(nb)
                    if bfs_mark[u] < bfs_id:
                        bfs_mark[u] = bfs_id
                        next_frontier[n_next] = nb
                        n_next += 1
                        if in_v[u] != stamp:
                            in_v[u] = stamp
                            n = _append(nb, seed_xyz, shape, v_flat, v_xyz, n, s1, s2)
            frontier, next_frontier = next_frontier, frontier
            n_front = n_next
            bfs_level += 1
        # c.1, c.2, eq. (1)-(2): refit the ellipsoid to every voxel added so far (the same
        # voxels give the same ellipsoid: reuse it).
        if n == fit_n:
            center, dirs, semi, ratio = best_center, best_dirs, best_semi, best_ratio
            cur, n_enc = best, n_best_enc
        else:
            fit_n = n
            center, dirs, semi = fit(
                v_xyz, n, s1, s2, sigma_scale, min_semi_axis, extent_padding, center_on_extent
            )
            cur = 1 - best
            ratio, n_enc = _enclosed(
                center, dirs, semi, seed_xyz, state, obj, group, shape, enc[cur]
            )
        # c: an ellipsoid whose empty-voxel rate exceeds the threshold is invalid; the expansion
        # ends and the last valid state is kept (voxels are appended in order, so truncating the
        # list restores it).
        if ratio > max_empty_ratio:
            n = best_n
            break
        # c: associate every occupied voxel of this object inside the shape that no ellipsoid
        # has taken yet.
        for e in range(n_enc):
            v = enc[cur, e]
            if in_v[v] != stamp:
                in_v[v] = stamp
                n = _append(v, seed_xyz, shape, v_flat, v_xyz, n, s1, s2)
        stall = stall + 1 if n == best_n else 0
        best_n, best_ratio, best, n_best_enc = n, ratio, cur, n_enc
        best_center, best_dirs, best_semi = center, dirs, semi
        if stall >= patience:
            break
        # c: move the search centre to the ellipsoid's voxel nearest to its new centre, "a
        # position more favorable to their growth". Distances within CENTER_TIE_EPS of the
        # nearest are ties, broken by the lowest index: centres often lie exactly between
        # voxels, and the last bit of a computed centre must not decide.
        dist2 = np.empty(n)
        for j in range(n):
            d0 = v_xyz[0, j] - center[0]
            d1 = v_xyz[1, j] - center[1]
            d2 = v_xyz[2, j] - center[2]
            dist2[j] = d0 * d0 + d1 * d1 + d2 * d2
        near = dist2.min() + CENTER_TIE_EPS
        moved_to = -1
        for j in range(n):
            if dist2[j] <= near and (moved_to < 0 or v_flat[j] < moved_to):
                moved_to = v_flat[j]
        # A fixed point (no growth, same centre, BFS exhausted) would repeat itself until the
        # patience runs out: stop now, with the same result.
        if stall and moved_to == center_voxel and n_front == 0:
            break
        center_voxel = moved_to
    out_center = best_center + seed_xyz
    return (
        v_flat[:n].copy(),
        enc[best, :n_best_enc].copy(),
        out_center,
        best_dirs,
        best_semi,
        best_ratio,
    )


@numba.njit(cache=True)
def _append(
    flat: int,
    seed_xyz: np.ndarray,
    shape: np.ndarray,
    v_flat: np.ndarray,
    v_xyz: np.ndarray,
    n: int,
    s1: np.ndarray,
    s2: np.ndarray,
) -> int:
    """Add voxel ``flat`` to the expansion's voxel list and running sums; returns the new
    count."""
    x = float(flat // (shape[1] * shape[2]) - seed_xyz[0])
    y = float((flat // shape[2]) % shape[1] - seed_xyz[1])
    z = float(flat % shape[2] - seed_xyz[2])
    v_flat[n] = flat
    v_xyz[0, n], v_xyz[1, n], v_xyz[2, n] = x, y, z
    s1[0] += x
    s1[1] += y
    s1[2] += z
    s2[0, 0] += x * x
    s2[0, 1] += x * y
    s2[0, 2] += x * z
    s2[1, 1] += y * y
    s2[1, 2] += y * z
    s2[2, 2] += z * z
    s2[1, 0], s2[2, 0], s2[2, 1] = s2[0, 1], s2[0, 2], s2[1, 2]
    return n + 1


@numba.njit(cache=True)
def refit_enclosing(
    xyz: np.ndarray,
    lab: np.ndarray,
    e: int,
    state: np.ndarray,
    shape: np.ndarray,
    sigma_scale: float,
    min_semi_axis: float,
    extent_padding: float,
    center_on_extent: bool,
    max_empty_ratio: float,
    min_shrink: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
    """The refit of ``move_cuts`` for ellipsoid ``e``: the fit of step c to the voxels labelled
    ``e`` (rows of ``xyz`` (N, 3), labels ``lab``), scaled up towards enclosing them all as far
    as the empty ratio allows (:func:`enclosing_scale`), or, where the fit itself breaks
    ``max_empty_ratio``, shrunk by a factor down to ``min_shrink`` until it keeps it. Returns its
    centre, directions and semi-axes, its voxel count and its empty ratio."""
    # Moments about the first voxel (exact: small integers, in any order), as fit_ellipsoid
    # takes them, gathered in one pass over the labels into room for all of them.
    rel = np.empty((3, lab.shape[0]))
    r0, r1, r2 = 0.0, 0.0, 0.0
    m1 = np.zeros(3)
    m2 = np.zeros(6)  # xx, xy, xz, yy, yz, zz
    n = 0
    for j in range(lab.shape[0]):
        if lab[j] != e:
            continue
        if n == 0:
            r0, r1, r2 = xyz[j, 0], xyz[j, 1], xyz[j, 2]
        x, y, z = xyz[j, 0] - r0, xyz[j, 1] - r1, xyz[j, 2] - r2
        rel[0, n], rel[1, n], rel[2, n] = x, y, z
        m1[0] += x
        m1[1] += y
        m1[2] += z
        m2[0] += x * x
        m2[1] += x * y
        m2[2] += x * z
        m2[3] += y * y
        m2[4] += y * z
        m2[5] += z * z
        n += 1
    ref = np.array([r0, r1, r2])
    s1 = m1
    s2 = np.array([[m2[0], m2[1], m2[2]], [m2[1], m2[3], m2[4]], [m2[2], m2[4], m2[5]]])
    center, dirs, semi = fit(
        rel, n, s1, s2, sigma_scale, min_semi_axis, extent_padding, center_on_extent
    )
    # The fit need not enclose its voxels (the mean-centred half extents leave the far side of
    # a lopsided set out), and voxels left outside every ellipsoid lower the coverage: scale it
    # up towards enclosing them, as far as the empty ratio allows.
    q_max = 0.0
    for k in range(n):
        x0, x1, x2 = rel[0, k] - center[0], rel[1, k] - center[1], rel[2, k] - center[2]
        q = 0.0
        for i in range(3):
            along = (dirs[i, 0] * x0 + dirs[i, 1] * x1 + dirs[i, 2] * x2) / semi[i]
            q = q + along * along
        q_max = q if k == 0 else max(q_max, q)
    center = center + ref
    scale, ratio = enclosing_scale(
        center, dirs, semi, math.sqrt(q_max), state, shape, max_empty_ratio
    )
    semi = semi * scale
    if ratio > max_empty_ratio:
        # The fit is too empty even before it is scaled to enclose its voxels: the largest
        # smaller ellipsoid (down to min_shrink) that keeps the criterion, by a 6-step
        # bisection; unchanged if none does.
        lo, hi = min_shrink, 1.0
        shrunk, shrunk_ratio = -1.0, ratio
        for _ in range(6):
            mid = 0.5 * (lo + hi)
            mid_ratio = empty_ratio(center, dirs, semi * mid, state, shape)
            if mid_ratio <= max_empty_ratio:
                lo, shrunk, shrunk_ratio = mid, mid, mid_ratio
            else:
                hi = mid
        if shrunk > 0.0:
            semi, ratio = semi * shrunk, shrunk_ratio
    return center, dirs, semi, n, ratio


@numba.njit(cache=True)
def empty_ratio(
    center: np.ndarray, dirs: np.ndarray, semi: np.ndarray, state: np.ndarray, shape: np.ndarray
) -> float:
    """Fraction of the lattice points inside an ellipsoid (the array's voxel coordinates) that
    are empty cells of ``state`` (flat, C order, of ``shape``); points outside the array count
    as empty, and an ellipsoid with no lattice point inside has ratio 1."""
    lo, hi, m = box_quadratic(center, dirs, semi)
    n_inside = 0
    n_occupied = 0
    for x in range(lo[0], hi[0] + 1):
        dx = float(x) - center[0]
        for y in range(lo[1], hi[1] + 1):
            dy = float(y) - center[1]
            q_xy = _q_xy(m, dx, dy)
            row_in = 0 <= x < shape[0] and 0 <= y < shape[1]
            z_first, z_last = _z_span(m, q_xy, dx, dy, center[2], lo[2], hi[2])
            for z in range(z_first, z_last + 1):
                if not _inside_z(m, q_xy, dx, dy, float(z) - center[2]):
                    continue
                n_inside += 1
                flat = (x * shape[1] + y) * shape[2] + z
                if row_in and 0 <= z < shape[2] and state[np.uint64(flat)] != EMPTY:
                    n_occupied += 1
    if n_inside == 0:
        return 1.0
    return (n_inside - n_occupied) / n_inside


@numba.njit(cache=True)
def enclosing_scale(
    center: np.ndarray,
    dirs: np.ndarray,
    semi: np.ndarray,
    full: float,
    state: np.ndarray,
    shape: np.ndarray,
    max_empty_ratio: float,
) -> tuple[float, float]:
    """``(scale, empty_ratio)``: the factor in [1, ``full``] applied to the semi-axes of an
    ellipsoid that encloses its voxels at ``full``: ``full`` if the :func:`empty_ratio` stays
    within ``max_empty_ratio`` there, else the largest passing factor a 6-step bisection finds
    (1 if none), with the ellipsoid's empty ratio at that factor."""
    if full <= 1.0:
        return 1.0, empty_ratio(center, dirs, semi, state, shape)
    full_ratio = empty_ratio(center, dirs, semi * full, state, shape)
    if full_ratio <= max_empty_ratio:
        return full, full_ratio
    lo, hi = 1.0, full
    ratio = -1.0  # the ratio at lo, computed only if no factor above 1 passes
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        mid_ratio = empty_ratio(center, dirs, semi * mid, state, shape)
        if mid_ratio <= max_empty_ratio:
            lo, ratio = mid, mid_ratio
        else:
            hi = mid
    if ratio < 0.0:
        ratio = empty_ratio(center, dirs, semi, state, shape)
    return lo, ratio


@numba.njit(cache=True)
def count_inside(
    points: np.ndarray, rows: np.ndarray, center: np.ndarray, dirs: np.ndarray, semi: np.ndarray
) -> int:
    """How many of the points ``points[rows]`` ((N, 3) voxel centres) lie inside the ellipsoid
    (``INSIDE_EPS`` on the surface)."""
    n_in = 0
    for j in range(rows.shape[0]):
        r = rows[j]
        d0, d1, d2 = points[r, 0] - center[0], points[r, 1] - center[1], points[r, 2] - center[2]
        q = 0.0
        for i in range(3):
            t = (d0 * dirs[i, 0] + d1 * dirs[i, 1] + d2 * dirs[i, 2]) / semi[i]
            q = q + t * t
        if q <= 1.0 + INSIDE_EPS:
            n_in += 1
    return n_in


@numba.njit(cache=True)
def best_union(
    xyz: np.ndarray,
    lab: np.ndarray,
    e: int,
    others: np.ndarray,
    state: np.ndarray,
    shape: np.ndarray,
    sigma_scale: float,
    min_semi_axis: float,
    extent_padding: float,
    center_on_extent: bool,
    max_empty_ratio: float,
    min_shrink: float,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, int, float]:
    """The ellipsoid of ``others`` (ascending ids) that ``absorb_slivers`` merges ellipsoid ``e``
    into: the one whose union with it, refitted (:func:`refit_enclosing`), keeps
    ``max_empty_ratio``, encloses all of ``e``'s voxels and is least empty (the first on ties).
    Returns its id (-1 for none) and the union's refit; ``lab`` is left as it came."""
    mine = np.flatnonzero(lab == e)
    best = -1
    best_center, best_dirs, best_semi = np.zeros(3), np.eye(3), np.ones(3)
    best_n, best_ratio = 0, 1.0
    for k in range(others.shape[0]):
        other = others[k]
        for j in range(mine.shape[0]):
            lab[mine[j]] = other
        center, dirs, semi, n, ratio = refit_enclosing(
            xyz, lab, other, state, shape, sigma_scale, min_semi_axis, extent_padding,
            center_on_extent, max_empty_ratio, min_shrink,
        )  # fmt: skip
        if ratio > max_empty_ratio or count_inside(xyz, mine, center, dirs, semi) < mine.shape[0]:
            continue
        if best < 0 or ratio < best_ratio:
            best, best_center, best_dirs, best_semi = other, center, dirs, semi
            best_n, best_ratio = n, ratio
    for j in range(mine.shape[0]):
        lab[mine[j]] = e
    return best, best_center, best_dirs, best_semi, best_n, best_ratio
