"""The passes after the decomposition's step d: moved cuts, split branches, cuts at narrowings,
absorbed slivers.

Each pass takes the decomposer (its labels over the padded, flattened box) and the accepted
ellipsoids, relabels voxels and returns the ellipsoids refitted where their voxels changed. None
is in the paper; each is a field of :class:`~vgd_ros.core.decomposition.vgd.DecompositionParams`
with its measurement there.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from vgd_ros.core.decomposition import ellipsoid_kernels, label_kernels, narrowing_kernels
from vgd_ros.core.decomposition.adjacency import (
    contacts,
    half_neighbour_offsets,
    neighbour_offsets,
)

if TYPE_CHECKING:
    from vgd_ros.core.decomposition.vgd import _Decomposer

__all__ = ["absorb_slivers", "move_cuts", "refit", "split_branches", "split_narrowings"]

#: One accepted ellipsoid: ``(object, (center, directions, semi_axes), n_voxels, empty_ratio)``
#: in padded voxel coordinates.
Accepted = tuple[int, tuple[np.ndarray, ...], int, float]
Found = list[Accepted]


def move_cuts(dec: _Decomposer, found: Found) -> Found:
    """Move the boundary of every pair of touching ellipsoids to the narrowest cross-section
    between their centres (see ``DecompositionParams.move_cuts``).

    Relabels ``dec.labels`` and returns ``found`` with each ellipsoid whose voxels changed
    refitted to them."""
    p = dec.p
    labels = dec.labels
    idx, xyz = dec.labelled()
    pairs, _, _ = contacts(labels, idx, dec.shape, p.connectivity)
    if len(pairs) == 0:
        return found
    lab = labels[idx].astype(np.int64)
    # The pair loop is sequential (a moved cut changes the next pair's voxels) and costs a few
    # dozen small array calls per pair in numpy: compiled, with the same float expressions.
    middle_semi = np.array([fit[2][1] for _, fit, _, _ in found])
    changed = label_kernels.move_cuts(
        xyz,
        lab,
        np.ascontiguousarray(pairs, dtype=np.int64),
        middle_semi,
        p.cut_radius_scale,
        p.cut_min_depth,
        p.min_voxels,
    )
    if not changed.any():
        return found
    before = labels[idx].astype(np.int64)
    out = list(found)
    # A refit that breaks max_empty_ratio (step c's criterion) undoes that ellipsoid's moves:
    # its voxels go back to it and the voxels it took to their owners; its partners are
    # refitted, and may in turn be undone. Each round restores one ellipsoid at least.
    while True:
        for e in np.flatnonzero(changed):
            out[e] = refit(dec, xyz, lab, int(e), found[e][0])
        broken = [e for e in np.flatnonzero(changed) if out[e][3] > p.max_empty_ratio]
        if not broken:
            break
        for e in broken:
            moved = (before == e) | (lab == e)
            lab[moved] = before[moved]
        changed = np.zeros(len(found), dtype=bool)
        differs = lab != before
        changed[lab[differs]] = True
        changed[before[differs]] = True
        for e in np.flatnonzero(~changed):
            out[e] = found[e]
    labels[idx] = lab
    return out


def refit(dec: _Decomposer, xyz: np.ndarray, lab: np.ndarray, e: int, group: int) -> Accepted:
    """Ellipsoid ``e`` refitted to its voxels after its cuts moved; where the fit to them is too
    empty even before it is scaled to enclose them, the largest smaller ellipsoid (down to
    ``MIN_SHRINK``) that keeps the criterion, its voxels staying as the cut put them."""
    center, dirs, semi, n_vox, ratio = ellipsoid_kernels.refit_enclosing(
        xyz, lab, e, *_refit_arguments(dec)
    )
    return (group, (center, dirs, semi), n_vox, ratio)


def _refit_arguments(dec: _Decomposer) -> tuple:
    """The grid and the fit's parameters, as the refitting kernels take them after the voxels."""
    p = dec.p
    return (
        dec.state,
        dec.shape_arr,
        p.sigma_scale,
        p.min_semi_axis,
        p.extent_padding,
        p.center == "extent",
        p.max_empty_ratio,
        MIN_SHRINK,
    )


#: Smallest factor a refitted ellipsoid is shrunk by to keep max_empty_ratio.
MIN_SHRINK = 0.5


def split_branches(dec: _Decomposer, found: Found) -> Found:
    """Take off every ellipsoid the branches its voxels fall apart into across its axes
    (see ``DecompositionParams.split_branches``); each branch goes to the other ellipsoid it
    touches most if that one's refit encloses it, else (with ``branch_new_ellipsoids``) becomes
    an ellipsoid of its own where it can, else stays."""
    labels = dec.labels
    idx, points = dec.labelled()
    if len(idx) == 0:
        return found
    lab = labels[idx].astype(np.int64)
    cut = _off_axis_branches(dec, idx, points, lab, found)
    if not cut.any():
        return found
    before = lab.copy()
    lab[cut] = _new_owners(dec, idx, before, cut)
    # An ellipsoid left with fewer than min_voxels (step d's minimum) keeps its branches.
    left = np.bincount(lab, minlength=len(found))
    short = (left > 0) & (left < dec.p.min_voxels)
    undo = short[before] & (lab != before)
    lab[undo] = before[undo]
    refitted = _return_unenclosed(dec, points, lab, before, found)
    out = list(found)
    if dec.p.branch_new_ellipsoids:
        _branches_of_their_own(dec, points, lab, before, cut, out)
        refitted = {}  # their own branches left other ellipsoids
    while True:
        changed = np.zeros(len(out), dtype=bool)
        differs = lab != before
        changed[lab[differs]] = True
        changed[before[differs]] = True
        counts = np.bincount(lab, minlength=len(out))
        out[: len(found)] = [out[e] if changed[e] else found[e] for e in range(len(found))]
        refits = np.flatnonzero(changed & (counts > 0))
        for e in refits:
            out[e] = refitted.get(int(e)) or refit(dec, points, lab, int(e), out[e][0])
        # A refit that even shrunk stays emptier than the criterion allows (a branch of an
        # oblique limb taken, the ellipsoid left with a thin rest): the moves into and out of
        # it are undone, and the others refitted again.
        too_empty = [int(e) for e in refits if out[e][3] > dec.p.max_empty_ratio]
        if not too_empty:
            return _renumber(dec, idx, lab, out, counts > 0)
        undo = differs & (np.isin(lab, too_empty) | np.isin(before, too_empty))
        lab[undo] = before[undo]
        refitted = {}


def _branches_of_their_own(
    dec: _Decomposer,
    points: np.ndarray,
    lab: np.ndarray,
    before: np.ndarray,
    cut: np.ndarray,
    out: Found,
) -> None:
    """The branches that stayed with their ellipsoid (no neighbour took them) become
    ellipsoids of their own, where they hold ``min_voxels`` and their fit keeps
    ``max_empty_ratio``; appended to ``out``, relabelled in ``lab``."""
    p = dec.p
    stay = np.flatnonzero(cut & (lab == before))
    if len(stay) < p.min_voxels:
        return
    cells = dec.labelled()[0][stay]
    roots = label_kernels.pieces(cells, before[stay], _half_neighbourhood(dec), dec.labels.size)
    for root in np.unique(roots):
        members = stay[roots == root]
        if len(members) < p.min_voxels:
            continue
        new = len(out)
        lab[members] = new
        fit = refit(dec, points, lab, new, out[int(before[members[0]])][0])
        if fit[3] <= p.max_empty_ratio:
            out.append(fit)
        else:
            lab[members] = before[members]


def _return_unenclosed(
    dec: _Decomposer, points: np.ndarray, lab: np.ndarray, before: np.ndarray, found: Found
) -> dict[int, Accepted]:
    """Give back, in ``lab``, the voxels an ellipsoid took from another where its refit
    encloses less than ``branch_enclosed_share`` of them (they would leave the coverage).
    Returns the refits whose ellipsoid's voxels did not change after them, by id."""
    moved = np.flatnonzero(lab != before)
    refitted = {}
    for e in np.unique(lab[moved]):
        fit = refitted[int(e)] = refit(dec, points, lab, int(e), found[e][0])
        taken = moved[lab[moved] == e]
        for source in np.unique(before[taken]):
            members = taken[before[taken] == source]
            share = _enclosed_count(fit, points, members) / len(members)
            if share < dec.p.branch_enclosed_share:
                lab[members] = before[members]
                refitted.pop(int(e), None)
                refitted.pop(int(source), None)
    return refitted


def _enclosed_count(fit: Accepted, points: np.ndarray, rows: np.ndarray) -> int:
    """How many of the points ``points[rows]`` (voxel centres) lie inside the ellipsoid of
    ``fit``."""
    center, dirs, semi = fit[1]
    return int(ellipsoid_kernels.count_inside(points, rows, center, dirs, semi))


def _off_axis_branches(
    dec: _Decomposer, idx: np.ndarray, points: np.ndarray, lab: np.ndarray, found: Found
) -> np.ndarray:
    """Which labelled voxels lie in a branch off their ellipsoid's axes: in a slice one voxel
    thick across any of its three axes where the ellipsoid's voxels form two or more 26-connected
    pieces of ``branch_min_voxels`` or more that hold ``branch_min_share`` of the slice's
    largest piece or more, every piece but the one the axis passes through (within one voxel);
    all of them where the axis passes through none (it runs in the gap between two thighs).
    Ellipsoids of fewer than twice ``branch_min_voxels`` are left."""
    p = dec.p
    centers = np.array([fit[0] for _, fit, _, _ in found])
    dirs = np.array([fit[1] for _, fit, _, _ in found])
    sliced = np.bincount(lab, minlength=len(found)) >= 2 * p.branch_min_voxels
    return label_kernels.off_axis_branches(
        idx, points, lab, centers, dirs, sliced,
        _half_neighbourhood(dec), dec.labels.size, p.branch_min_voxels, p.branch_min_share,
        _AXIS_RADIUS,
    )  # fmt: skip


#: How near the axis (voxels) a piece of a slice must come to be the one the axis runs through.
_AXIS_RADIUS = 1.0


def _half_neighbourhood(dec: _Decomposer) -> np.ndarray:
    """Flat offsets of half of the 26-neighbourhood (each voxel pair once) in the decomposer's
    box: enough for the connected pieces, since joining is symmetric."""
    strides = np.array([dec.shape[1] * dec.shape[2], dec.shape[2], 1], dtype=np.int64)
    return half_neighbour_offsets(26) @ strides


def _new_owners(dec: _Decomposer, idx: np.ndarray, lab: np.ndarray, cut: np.ndarray) -> np.ndarray:
    """The ellipsoid each cut voxel goes to: per 26-connected branch of cut voxels, the other
    ellipsoid whose voxels it touches most (the lowest id on ties), else its own."""
    strides = np.array([dec.shape[1] * dec.shape[2], dec.shape[2], 1], dtype=np.int64)
    return label_kernels.branch_owners(
        idx[cut],
        lab[cut],
        dec.labels,
        _half_neighbourhood(dec),
        neighbour_offsets(dec.p.connectivity) @ strides,
        int(lab.max()) + 1,
    )


def split_narrowings(dec: _Decomposer, found: Found) -> Found:
    """Cut every ellipsoid in two where its voxels narrow along its longest axis (see
    ``DecompositionParams.split_narrowings``): the lower half keeps its place in ``found``, the
    upper one is appended.

    A cut stands only if both halves, refitted, keep ``max_empty_ratio`` and enclose as many of
    their voxels as the whole did (the coverage never falls)."""
    p = dec.p
    labels = dec.labels
    idx, points = dec.labelled()
    if len(idx) == 0:
        return found
    lab = labels[idx].astype(np.int64)
    out = list(found)
    min_side = max(p.narrowing_min_voxels, p.min_voxels)  # each half is an ellipsoid (step d)
    narrowing = (p.narrowing_depth, min_side, p.narrowing_side_quantile)
    sizes = np.bincount(lab, minlength=len(out)).astype(float)
    for e, (group, (center, dirs, semi), n_voxels, _) in enumerate(found):
        if n_voxels < 2 * min_side:
            continue
        # The profile counts the slivers on its surface too (ellipsoids mostly inside it): one
        # that took a patch of a cylinder's skin is no narrowing of the cylinder.
        counted, along = narrowing_kernels.narrowing_profile(
            points, lab, e, center, dirs, semi, sizes
        )
        neck = _narrowest_slice(np.bincount(along), *narrowing)
        if neck is None:
            continue
        own = lab[counted] == e
        members = counted[own]
        upper = members[along[own] > neck]
        lower = members[along[own] <= neck]
        if min(len(upper), len(lower)) < min_side:
            continue
        lab[upper] = len(out)
        lower_fit = refit(dec, points, lab, e, group)
        upper_fit = refit(dec, points, lab, len(out), group)
        enclosed = _enclosed_count(lower_fit, points, lower) + _enclosed_count(
            upper_fit, points, upper
        )
        if max(lower_fit[3], upper_fit[3]) > p.max_empty_ratio or enclosed < _enclosed_count(
            found[e], points, members
        ):
            lab[upper] = e  # a half breaks max_empty_ratio, or the two cover less than the whole
            continue
        out[e] = lower_fit
        out.append(upper_fit)
        sizes[e] = len(lower)
        sizes = np.append(sizes, len(upper))
    labels[idx] = lab
    return out


def _narrowest_slice(
    counts: np.ndarray, depth: float, min_side: int, side_quantile: float
) -> int | None:
    """The slice of a profile (voxels per slice) to cut after: the one whose count is smallest
    against the ``side_quantile`` of the slices on its narrower side, where that quantile holds
    ``1 + depth`` times its count or more on both sides and each side of the cut ``min_side``
    voxels or more (the slice itself goes with the lower side). None where no slice qualifies
    (lowest index on ties)."""
    neck = narrowing_kernels.narrowest_slice(
        np.ascontiguousarray(counts, dtype=np.int64), float(depth), int(min_side), side_quantile
    )
    return None if neck < 0 else int(neck)


def absorb_slivers(dec: _Decomposer, found: Found) -> Found:
    """Merge every ellipsoid of fewer than ``absorb_voxels`` voxels into the touching one whose
    union with it, refitted, is least empty, if that union keeps ``max_empty_ratio`` and
    encloses all of the small one's voxels (see ``DecompositionParams.absorb_voxels``).
    Smallest first (lowest id on ties)."""
    p = dec.p
    small = sorted((n, e) for e, (_, _, n, _) in enumerate(found) if n < p.absorb_voxels)
    if not small:
        return found
    labels = dec.labels
    idx, xyz = dec.labelled()
    pairs, _, _ = contacts(labels, idx, dec.shape, p.connectivity)
    if len(pairs) == 0:
        return found
    lab = labels[idx].astype(np.int64)
    neighbours: dict[int, set[int]] = {e: set() for e in range(len(found))}
    for a, b in pairs:
        neighbours[int(a)].add(int(b))
        neighbours[int(b)].add(int(a))
    out = list(found)
    alive = np.ones(len(found), dtype=bool)
    for _, e in small:
        if out[e][2] >= p.absorb_voxels:
            continue  # it has absorbed enough itself
        # The candidates' unions are refitted in one compiled call (a few dozen a frame).
        other, center, dirs, semi, n_vox, ratio = ellipsoid_kernels.best_union(
            xyz, lab, e, np.array(sorted(neighbours[e]), dtype=np.int64), *_refit_arguments(dec)
        )
        if other < 0:
            continue
        out[other] = (out[other][0], (center, dirs, semi), n_vox, ratio)
        lab[lab == e] = other
        alive[e] = False
        for n in neighbours.pop(e):
            neighbours[n].discard(e)
            if n != other:
                neighbours[n].add(other)
                neighbours[other].add(n)
    return _renumber(dec, idx, lab, out, alive)


def _renumber(
    dec: _Decomposer, idx: np.ndarray, lab: np.ndarray, found: Found, alive: np.ndarray
) -> Found:
    """Write ``lab`` back to the decomposer's labels with the ids of the ellipsoids left
    (``alive``) renumbered in order, and return those."""
    new_id = np.cumsum(alive) - 1
    dec.labels[idx] = new_id[lab]
    return [f for f, keep in zip(found, alive, strict=True) if keep]
