"""Compiled kernels over the decomposer's voxel marks and labels (numba).

The seedable voxel after a position and the component search (step a), the seed at the per-axis
mode (step b), the contacts between labels (the joints and ``move_cuts``), the pair loop of
``move_cuts`` and the connected pieces and new owners of ``split_branches``' branches. An
ellipsoid's own kernels (fit, inside tests, expansion, refits) are in
:mod:`vgd_ros.core.decomposition.ellipsoid_kernels`, those of ``split_narrowings`` in
:mod:`vgd_ros.core.decomposition.narrowing_kernels`; :mod:`vgd_ros.core.decomposition.vgd`
keeps the algorithm's outer structure in numpy.

The grids the kernels work on are the decomposer's: cropped to the occupied box, padded with
empty voxels and flattened in C order, so a voxel's neighbours are ``flat + offset`` with no
bounds checks (the padding is at least one voxel and covers the lone-voxel ellipsoid).

Floating point: no ``fastmath``, so LLVM neither reassociates nor fuses multiply-adds; every
expression is evaluated in the order written, which makes the results bit-reproducible for a
given machine and LAPACK build.

Compiled code is cached next to this file (``cache=True``). Numba's cache is keyed on the file
of the compiled function only: no kernel here calls a kernel or reads a constant of another
module, so an edit anywhere still recompiles what it changes.

References:
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §5.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "NOT_FREE",
    "TIE_HIGHEST",
    "TIE_LOWEST",
    "TIE_MIDDLE",
    "branch_owners",
    "component",
    "contacts",
    "first_seedable",
    "move_cuts",
    "next_seed",
    "off_axis_branches",
    "off_axis_pieces",
    "pieces",
    "seed_voxel",
]

# BFS visit stamp of the voxels that are not free: larger than any BFS id, so one comparison
# (mark < current BFS id) tests "free and not yet visited".
NOT_FREE = np.iinfo(np.int32).max

# Mode tie-break codes (DecompositionParams.mode_tie_break).
TIE_LOWEST, TIE_MIDDLE, TIE_HIGHEST = 0, 1, 2


@numba.njit(cache=True)
def first_seedable(seed_mark: np.ndarray, occupied_idx: np.ndarray, start: int) -> int:
    """Position in ``occupied_idx`` (flat indices, raster order) of the first voxel at or after
    ``start`` that may still seed (``seed_mark`` below NOT_FREE); ``len(occupied_idx)`` when
    none is left."""
    k = start
    while k < occupied_idx.shape[0] and seed_mark[occupied_idx[k]] == NOT_FREE:
        k += 1
    return k


@numba.njit(cache=True)
def component(
    seed_mark: np.ndarray, offsets: np.ndarray, first: int, stamp: int, out: np.ndarray
) -> int:
    """Step a: the voxels connected to ``first`` through voxels that may still seed (BFS over
    the neighbour ``offsets``), written to ``out`` (flat indices; room for every occupied
    voxel); returns their count. ``seed_mark`` holds NOT_FREE for the voxels that may not seed
    and a visit stamp below ``stamp`` for the others: one comparison tests both, and the
    visits are marked with ``stamp``."""
    out[0] = first
    seed_mark[first] = stamp
    n, head = 1, 0
    while head < n:
        v = out[head]
        head += 1
        # Indexed loops: iterating over an array directly compiles to slower code.
        for k in range(offsets.shape[0]):
            nb = v + offsets[k]
            # An unsigned index skips the wraparound of negative ones; the padding keeps every
            # neighbour in the array.
            if seed_mark[np.uint64(nb)] < stamp:
                seed_mark[np.uint64(nb)] = stamp
                out[n] = nb
                n += 1
    return n


@numba.njit(cache=True)
def next_seed(
    seed_mark: np.ndarray,
    occupied_idx: np.ndarray,
    start: int,
    offsets: np.ndarray,
    counters: np.ndarray,
    out: np.ndarray,
    obj: np.ndarray,
    obj_free: np.ndarray,
    min_voxels: int,
    shape: np.ndarray,
    tie_break: int,
) -> tuple[int, int, int]:
    """Steps a and b in one call: from position ``start`` of ``occupied_idx``, the first voxel
    that may still seed (:func:`first_seedable`), its component (:func:`component`, stamped
    with ``counters[0]``, advanced here, and written to ``out``) and the component's seed
    (:func:`seed_voxel`). A component of an object with fewer than ``min_voxels`` free voxels
    (``obj_free``, per object ``obj``) cannot yield an ellipsoid: it is marked NOT_FREE and
    the search goes on. Returns the position, the component's size and the seed; the size is
    0 when no voxel is left to seed."""
    position = start
    while True:
        position = first_seedable(seed_mark, occupied_idx, position)
        if position == occupied_idx.shape[0]:
            return position, 0, -1
        first = occupied_idx[position]
        counters[0] += 1
        n = component(seed_mark, offsets, first, counters[0], out)
        if obj_free[obj[first]] >= min_voxels:
            return position, n, seed_voxel(out[:n], shape, tie_break)
        for j in range(n):
            seed_mark[out[j]] = NOT_FREE


@numba.njit(cache=True)
def contacts(
    flat_labels: np.ndarray, idx: np.ndarray, offsets: np.ndarray, shape: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of labels whose voxels are neighbours (see
    :func:`vgd_ros.core.decomposition.adjacency.contacts`): ``flat_labels`` C-order over an
    array of ``shape`` whose border is unlabelled, ``idx`` the flat indices of its labelled voxels,
    ``offsets`` (K, 3) the half of the neighbourhood that visits each voxel pair once.

    Returns ``(pairs, counts, midpoints)``. The midpoints are sums of half-integers, exact in
    any order, divided by the counts: the same numbers as numpy's gather, ``unique`` and
    ``add.at`` gave, without their arrays of every voxel times every offset."""
    flat_offsets = (offsets[:, 0] * shape[1] + offsets[:, 1]) * shape[2] + offsets[:, 2]
    # First pass: which offsets of each voxel touch another label (a bit each, at most 13),
    # so that the second pass, which records the contacts, visits only the boundary voxels.
    hit_bits = np.zeros(idx.shape[0], dtype=np.uint16)
    n_hits, top = 0, -1
    for v in range(idx.shape[0]):
        la = flat_labels[idx[v]]
        bits = 0
        for o in range(flat_offsets.shape[0]):
            lb = flat_labels[np.uint64(idx[v] + flat_offsets[o])]
            if lb >= 0 and lb != la:
                bits |= 1 << o
                n_hits += 1
                top = max(top, la, lb)
        hit_bits[v] = bits
    n = np.int64(top) + 1
    keys = np.empty(n_hits, dtype=np.int64)
    mids = np.empty((n_hits, 3))
    h = 0
    for v in range(idx.shape[0]):
        if hit_bits[v] == 0:
            continue
        i = idx[v]
        la = np.int64(flat_labels[i])
        x, y, z = i // (shape[1] * shape[2]), (i // shape[2]) % shape[1], i % shape[2]
        for o in range(flat_offsets.shape[0]):
            if hit_bits[v] & (1 << o):
                lb = np.int64(flat_labels[i + flat_offsets[o]])
                keys[h] = min(la, lb) * n + max(la, lb)
                mids[h, 0] = x + offsets[o, 0] / 2.0
                mids[h, 1] = y + offsets[o, 1] / 2.0
                mids[h, 2] = z + offsets[o, 2] / 2.0
                h += 1
    order = _order_by_pair(keys, n)
    n_pairs = 0
    for h in range(n_hits):
        if h == 0 or keys[order[h]] != keys[order[h - 1]]:
            n_pairs += 1
    pairs = np.empty((n_pairs, 2), dtype=np.int64)
    counts = np.zeros(n_pairs, dtype=np.int64)
    sums = np.zeros((n_pairs, 3))
    k = -1
    for h in range(n_hits):
        key = keys[order[h]]
        if h == 0 or key != keys[order[h - 1]]:
            k += 1
            pairs[k, 0], pairs[k, 1] = key // n, key % n
        counts[k] += 1
        for d in range(3):
            sums[k, d] += mids[order[h], d]
    for k in range(n_pairs):
        for d in range(3):
            sums[k, d] = sums[k, d] / counts[k]
    return pairs, counts, sums


@numba.njit(cache=True)
def _order_by_pair(keys: np.ndarray, n: int) -> np.ndarray:
    """The stable ascending order of ``keys`` = ``a * n + b`` (0 <= a, b < n): two counting
    sorts, by b then by a, each linear in the keys and ``n``."""
    m = keys.shape[0]
    by_b = np.empty(m, dtype=np.int64)
    start = np.zeros(n + 1, dtype=np.int64)
    for h in range(m):
        start[keys[h] % n + 1] += 1
    for k in range(n):
        start[k + 1] += start[k]
    for h in range(m):
        b = keys[h] % n
        by_b[start[b]] = h
        start[b] += 1
    order = np.empty(m, dtype=np.int64)
    start[:] = 0
    for h in range(m):
        start[keys[h] // n + 1] += 1
    for k in range(n):
        start[k + 1] += start[k]
    for i in range(m):
        h = by_b[i]
        a = keys[h] // n
        order[start[a]] = h
        start[a] += 1
    return order


@numba.njit(cache=True)
def _mode(values: np.ndarray, tie_break: int) -> int:
    """Most frequent of the non-negative ints ``values``; ties broken by ``tie_break``."""
    counts = np.zeros(values.max() + 1, dtype=np.int64)
    for j in range(values.shape[0]):
        counts[values[j]] += 1
    top, n_tied = 0, 0
    for v in range(counts.shape[0]):
        c = counts[v]
        if c > top:
            top, n_tied = c, 1
        elif c == top:
            n_tied += 1
    if tie_break == TIE_LOWEST:
        pick = 0
    elif tie_break == TIE_MIDDLE:
        pick = (n_tied - 1) // 2
    else:
        pick = n_tied - 1
    for v in range(counts.shape[0]):
        if counts[v] == top:
            if pick == 0:
                return v
            pick -= 1
    return -1  # unreachable: values is not empty


@numba.njit(cache=True)
def seed_voxel(voxels: np.ndarray, shape: np.ndarray, tie_break: int) -> int:
    """Step b: the voxel of a component (flat indices) nearest to the per-axis mode of its
    voxel positions (footnote 1 of the paper); the lowest flat index on ties."""
    n = voxels.shape[0]
    xyz = np.empty((3, n), dtype=np.int64)
    for j in range(n):
        v = voxels[j]
        xyz[0, j] = v // (shape[1] * shape[2])
        xyz[1, j] = (v // shape[2]) % shape[1]
        xyz[2, j] = v % shape[2]
    mode = np.empty(3, dtype=np.int64)
    for k in range(3):
        lo = xyz[k].min()
        mode[k] = _mode(xyz[k] - lo, tie_break) + lo
    best, best_d2 = -1, -1
    for j in range(n):
        d2 = 0
        for k in range(3):
            d = xyz[k, j] - mode[k]
            d2 += d * d
        if best < 0 or d2 < best_d2 or (d2 == best_d2 and voxels[j] < best):
            best, best_d2 = voxels[j], d2
    return best


@numba.njit(cache=True)
def move_cuts(
    xyz: np.ndarray,
    lab: np.ndarray,
    pairs: np.ndarray,
    middle_semi: np.ndarray,
    radius_scale: float,
    min_depth: float,
    min_voxels: int,
) -> np.ndarray:
    """The pair loop of ``DecompositionParams.move_cuts``: for each pair ``(a, b)`` of touching
    ellipsoids in order, move the voxels of the tube between their centres to the side of the
    narrowest slice they lie on (see :func:`vgd_ros.core.decomposition.refine.move_cuts`).

    ``xyz`` (N, 3) are the coordinates of the labelled voxels, ``lab`` (N,) int64 their
    ellipsoid ids, relabelled in place; ``pairs`` (K, 2) the touching ids ``a < b``;
    ``middle_semi`` the middle semi-axis of each ellipsoid. Returns which ellipsoids changed.
    Each ellipsoid's voxels are kept as a list (ascending positions) updated as voxels move, so
    a pair costs its own voxels rather than a pass over all of them.
    """
    n_ell = middle_semi.shape[0]
    # Counting sort of the positions by label: each list ascending.
    start = np.zeros(n_ell + 1, dtype=np.int64)
    for j in range(lab.shape[0]):
        start[lab[np.uint64(j)] + 1] += 1
    for e in range(n_ell):
        start[e + 1] += start[e]
    order = np.empty(lab.shape[0], dtype=np.int64)
    fill = start[:-1].copy()
    for j in range(lab.shape[0]):
        e = lab[np.uint64(j)]
        order[fill[e]] = j
        fill[e] += 1
    members = [order[start[e] : start[e + 1]] for e in range(n_ell)]
    changed = np.zeros(n_ell, dtype=np.bool_)
    tube = np.empty(lab.shape[0], dtype=np.int64)
    slice_of = np.empty(lab.shape[0], dtype=np.int64)
    for i in range(pairs.shape[0]):
        a, b = pairs[i, 0], pairs[i, 1]
        ma, mb = members[a], members[b]
        ca = _mean_of(xyz, ma)
        cb = _mean_of(xyz, mb)
        d0, d1, d2 = cb[0] - ca[0], cb[1] - ca[1], cb[2] - ca[2]
        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        n_slices = math.floor(length)
        if n_slices < 3:
            continue
        ax0, ax1, ax2 = d0 / length, d1 / length, d2 / length
        sel = _merged(ma, mb)
        radius = radius_scale * min(middle_semi[a], middle_semi[b])
        r2 = radius * radius
        count = np.zeros(n_slices, dtype=np.int64)
        n_tube = 0
        for j in range(sel.shape[0]):
            p = np.uint64(sel[j])
            rel0, rel1, rel2 = xyz[p, 0] - ca[0], xyz[p, 1] - ca[1], xyz[p, 2] - ca[2]
            t = rel0 * ax0 + rel1 * ax1 + rel2 * ax2
            off0, off1, off2 = rel0 - t * ax0, rel1 - t * ax1, rel2 - t * ax2
            radial2 = off0 * off0 + off1 * off1 + off2 * off2
            if radial2 <= r2 and t >= 0.0 and t < n_slices:
                k = math.floor(t)  # slice k holds t in [k, k + 1)
                tube[n_tube] = sel[j]
                slice_of[n_tube] = k
                n_tube += 1
                count[k] += 1
        m = np.argmin(count)  # the narrowest slice, the first on ties
        # Only a narrowing moves the cut: wider slices on both sides of it.
        if m == 0 or m == n_slices - 1:
            continue
        wide = min(count[:m].max(), count[m + 1 :].max())
        if count[m] > (1.0 - min_depth) * wide:
            continue
        # The narrowest slice's own voxels keep their ellipsoid: the cut runs through it.
        gain_a, moved = 0, False
        for j in range(n_tube):
            k = slice_of[j]
            old = lab[np.uint64(tube[j])]
            new = a if k < m else (b if k > m else old)
            if new != old:
                moved = True
                gain_a += 1 if new == a else -1
        if not moved:
            continue
        if min(ma.shape[0] + gain_a, mb.shape[0] - gain_a) < min_voxels:
            continue
        for j in range(n_tube):
            k = slice_of[j]
            if k < m:
                lab[np.uint64(tube[j])] = a
            elif k > m:
                lab[np.uint64(tube[j])] = b
        new_a = np.empty(ma.shape[0] + gain_a, dtype=np.int64)
        new_b = np.empty(mb.shape[0] - gain_a, dtype=np.int64)
        n_a, n_b = 0, 0
        for j in range(sel.shape[0]):
            if lab[np.uint64(sel[j])] == a:
                new_a[n_a] = sel[j]
                n_a += 1
            else:
                new_b[n_b] = sel[j]
                n_b += 1
        members[a], members[b] = new_a, new_b
        changed[a] = True
        changed[b] = True
    return changed


@numba.njit(cache=True)
def _mean_of(xyz: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Mean of the rows ``rows`` of ``xyz`` (N, 3), summed in order then divided (exact for
    integer coordinates, as numpy's ``mean``)."""
    s0, s1, s2 = 0.0, 0.0, 0.0
    for j in range(rows.shape[0]):
        p = np.uint64(rows[j])
        s0 += xyz[p, 0]
        s1 += xyz[p, 1]
        s2 += xyz[p, 2]
    n = rows.shape[0]
    return np.array([s0 / n, s1 / n, s2 / n])


@numba.njit(cache=True)
def _merged(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """The ascending union of two disjoint ascending int arrays."""
    out = np.empty(first.shape[0] + second.shape[0], dtype=np.int64)
    i, j = 0, 0
    for k in range(out.shape[0]):
        if j == second.shape[0] or (i < first.shape[0] and first[i] < second[j]):
            out[k] = first[i]
            i += 1
        else:
            out[k] = second[j]
            j += 1
    return out


@numba.njit(cache=True)
def pieces(cells: np.ndarray, keys: np.ndarray, flat_offsets: np.ndarray, size: int) -> np.ndarray:
    """The connected pieces of voxels that share a key: ``cells`` (N,) distinct flat indices
    into an array of ``size`` cells whose border holds none of them, ``keys`` (N,) int64, two
    voxels neighbours when their cells differ by one of ``flat_offsets`` and their keys are
    equal. Returns, per voxel, the position of the first voxel (lowest position) of its piece."""
    where = np.full(size, -1, dtype=np.int64)
    for v in range(cells.shape[0]):
        where[cells[v]] = v
    return _pieces_at(cells, keys, flat_offsets, where)


@numba.njit(cache=True)
def _pieces_at(
    cells: np.ndarray, keys: np.ndarray, flat_offsets: np.ndarray, where: np.ndarray
) -> np.ndarray:
    """:func:`pieces` given ``where``: the position of each cell's voxel, -1 for the others."""
    parent = np.arange(cells.shape[0])
    for v in range(cells.shape[0]):
        for o in range(flat_offsets.shape[0]):
            u = where[np.uint64(cells[v] + flat_offsets[o])]
            if u < 0 or keys[u] != keys[v]:
                continue
            # Union by the lower root, so each root is its piece's first voxel.
            a, b = v, u
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a < b:
                parent[b] = a
            elif b < a:
                parent[a] = b
    for v in range(cells.shape[0]):
        r = v
        while parent[r] != r:
            r = parent[r]
        parent[v] = r
    return parent


@numba.njit(cache=True)
def branch_owners(
    cells: np.ndarray,
    own: np.ndarray,
    flat_labels: np.ndarray,
    half_offsets: np.ndarray,
    offsets: np.ndarray,
    n_labels: int,
) -> np.ndarray:
    """The ellipsoid each cut voxel goes to (see
    :func:`vgd_ros.core.decomposition.refine._new_owners`): ``cells`` (N,) the cut voxels' flat
    indices into ``flat_labels`` (their ellipsoids ``own``, labels below ``n_labels``, an
    unlabelled border), grouped into 26-connected branches over ``half_offsets``; per branch,
    the ellipsoid other than a voxel's own that the branch's voxels touch most over the
    neighbour ``offsets`` (cut voxels not counted; the lowest id on ties), else each voxel's
    own."""
    n = cells.shape[0]
    roots = pieces(cells, np.zeros(n, dtype=np.int64), half_offsets, flat_labels.shape[0])
    branch = np.full(n, -1, dtype=np.int64)  # branches numbered in order of their roots
    n_branches = 0
    for v in range(n):
        if roots[v] == v:
            branch[v] = n_branches
            n_branches += 1
    cut = np.zeros(flat_labels.shape[0], dtype=np.bool_)
    for v in range(n):
        branch[v] = branch[roots[v]]
        cut[cells[v]] = True
    votes = np.zeros((n_branches, n_labels), dtype=np.int64)
    for v in range(n):
        for o in range(offsets.shape[0]):
            nb = np.uint64(cells[v] + offsets[o])
            other = flat_labels[nb]
            if other >= 0 and not cut[nb] and other != own[v]:
                votes[branch[v], other] += 1
    out = own.copy()
    for v in range(n):
        row = votes[branch[v]]
        best = 0
        for e in range(1, n_labels):
            if row[e] > row[best]:
                best = e
        if row[best] > 0:
            out[v] = best
    return out


@numba.njit(cache=True)
def off_axis_branches(
    cells: np.ndarray,
    xyz: np.ndarray,
    lab: np.ndarray,
    centers: np.ndarray,
    dirs: np.ndarray,
    sliced: np.ndarray,
    flat_offsets: np.ndarray,
    size: int,
    min_voxels: int,
    min_share: float,
    axis_radius: float,
) -> np.ndarray:
    """Which labelled voxels lie in a branch off their ellipsoid's axes (see
    :func:`vgd_ros.core.decomposition.refine._off_axis_branches`): ``cells`` (N,) their flat
    indices into an array of ``size`` cells, ``xyz`` (N, 3) their coordinates, ``lab`` (N,) their
    ellipsoids, whose ``centers`` (E, 3) and axis ``dirs`` (E, 3, 3) are given; only the voxels
    of the ellipsoids ``sliced`` (E,) marks can be cut. For each axis, the pieces of the slices
    one voxel thick across it (:func:`pieces`, two voxels neighbours when their cells differ by
    one of ``flat_offsets``), and the voxels off the axis among them
    (:func:`off_axis_pieces`)."""
    n = cells.shape[0]
    where = np.full(size, -1, dtype=np.int32)
    for v in range(n):
        where[cells[v]] = v
    cut = np.zeros(n, dtype=np.bool_)
    radial = np.empty(n)
    key = np.empty(n, dtype=np.int64)
    for k in range(3):
        slab_min, slab_max = 0, 0
        for v in range(n):
            e = lab[v]
            r0 = xyz[v, 0] - centers[e, 0]
            r1 = xyz[v, 1] - centers[e, 1]
            r2 = xyz[v, 2] - centers[e, 2]
            a0, a1, a2 = dirs[e, k, 0], dirs[e, k, 1], dirs[e, k, 2]
            t = r0 * a0 + r1 * a1 + r2 * a2
            o0, o1, o2 = r0 - t * a0, r1 - t * a1, r2 - t * a2
            radial[v] = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
            slab = math.floor(t)
            key[v] = slab
            if v == 0 or slab < slab_min:
                slab_min = slab
            if v == 0 or slab > slab_max:
                slab_max = slab
        n_slabs = slab_max - slab_min + 1
        for v in range(n):
            key[v] = lab[v] * n_slabs + (key[v] - slab_min)  # one slice of one ellipsoid
        piece = _pieces_at(cells, key, flat_offsets, where)
        off = off_axis_pieces(
            piece, key, radial, centers.shape[0] * n_slabs, min_voxels, min_share, axis_radius
        )
        for v in range(n):
            if off[v] and sliced[lab[v]]:
                cut[v] = True
    return cut


@numba.njit(cache=True)
def off_axis_pieces(
    piece: np.ndarray,
    key: np.ndarray,
    radial: np.ndarray,
    n_keys: int,
    min_voxels: int,
    min_share: float,
    axis_radius: float,
) -> np.ndarray:
    """The voxels of ``split_branches``' branches in one slicing: ``piece`` (N,) the root of each
    voxel's piece (:func:`pieces`), ``key`` (N,) its slice in ``0..n_keys-1``, ``radial`` (N,) its
    distance to the axis. In a slice with two or more pieces of ``min_voxels`` or more that hold
    ``min_share`` of its largest piece or more, every voxel outside the piece of the voxel
    nearest the axis (the first one on ties), if that voxel is within ``axis_radius``; all of
    them if not."""
    n = piece.shape[0]
    size = np.zeros(n, dtype=np.int64)
    for v in range(n):
        size[piece[v]] += 1
    largest = np.zeros(n_keys, dtype=np.int64)
    for v in range(n):
        if piece[v] == v:
            largest[key[v]] = max(largest[key[v]], size[v])
    counted = np.zeros(n_keys, dtype=np.int64)
    nearest = np.full(n_keys, -1, dtype=np.int64)
    for v in range(n):
        k = key[v]
        if piece[v] == v and size[v] >= max(min_voxels, min_share * largest[k]):
            counted[k] += 1
        if nearest[k] < 0 or radial[v] < radial[nearest[k]]:
            nearest[k] = v
    out = np.zeros(n, dtype=np.bool_)
    for v in range(n):
        k = key[v]
        if counted[k] >= 2:
            held = nearest[k]
            out[v] = radial[held] > axis_radius or piece[v] != piece[held]
    return out
