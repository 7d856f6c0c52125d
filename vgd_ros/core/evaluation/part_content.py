"""Which true parts each ellipsoid holds, and the ellipsoids that bridge unjoined parts.

The adjusted Rand index says how far a decomposition is from the truth, not where it fails. This
module reports, per ellipsoid, the true parts among its voxels, and counts the failure that the
empty ratio cannot see when two branches of the volume lie close together: one ellipsoid holding
a substantial piece of each of two parts that are not joined in the true skeleton (both thighs;
a thigh and a forearm hanging against it; parts of two different objects).

An ellipsoid *bridges* two true parts A and B when it holds at least ``min_share`` of A's
occupied voxels and at least ``min_share`` of B's, and neither is the other's parent. The share
is of the part (not of the ellipsoid), so a pelvis ellipsoid that takes the tops of both thighs
counts, however many pelvis voxels dilute it, and a speck that touches two parts does not.

A bridge is *across branches* when neither part is an ancestor of the other (both thighs; a
thigh and a forearm): the ellipsoid spans a gap between two limbs. The others run along one
chain of the tree: a straight arm taken whole from the upper arm to the hand, but also the
torso with the forearm hanging beside it; the tree cannot tell these apart, so both kinds
count as bridging, and the report says which kind each bridge is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEFAULT_MIN_SHARE",
    "EllipsoidContent",
    "FrameContent",
    "PartShare",
    "part_content",
]

#: Least share of each of two unjoined parts that makes an ellipsoid a bridge (issue 17).
DEFAULT_MIN_SHARE = 0.2


@dataclass(frozen=True)
class PartShare:
    """One true part among an ellipsoid's voxels.

    Attributes:
        part: true part id.
        n_voxels: occupied voxels of the part labelled with the ellipsoid.
        share: ``n_voxels`` / the ellipsoid's occupied voxels.
        of_part: ``n_voxels`` / the part's occupied voxels.
    """

    part: int
    n_voxels: int
    share: float
    of_part: float


@dataclass(frozen=True)
class EllipsoidContent:
    """The true parts of one ellipsoid's voxels.

    Attributes:
        ellipsoid: ellipsoid id.
        n_voxels: occupied voxels labelled with it.
        outside_share: share of them inside no true part (the visual hull's surplus).
        parts: the parts it holds, most voxels first (ties: smaller id first).
        bridges: ``(a, b)`` pairs, ``a < b``, of unjoined parts it holds ``min_share`` of each.
        across_branches: those of ``bridges`` whose parts are on different branches.
    """

    ellipsoid: int
    n_voxels: int
    outside_share: float
    parts: tuple[PartShare, ...]
    bridges: tuple[tuple[int, int], ...]
    across_branches: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class FrameContent:
    """The per-ellipsoid report of one frame and its counts.

    Attributes:
        ellipsoids: one entry per ellipsoid id ``0 .. n_ellipsoids - 1``.
        n_true_parts: true parts with at least one occupied voxel.
        n_bridging: ellipsoids with at least one bridge.
        n_bridging_branches: ellipsoids with at least one bridge across branches.
        count_ratio: ellipsoids / ``n_true_parts`` (nan when no true part is occupied).
    """

    ellipsoids: tuple[EllipsoidContent, ...]
    n_true_parts: int
    n_bridging: int
    n_bridging_branches: int
    count_ratio: float


def part_content(
    labels: np.ndarray,
    truth: np.ndarray,
    occupied: np.ndarray,
    n_ellipsoids: int,
    joints: Iterable[tuple[int, int]],
    *,
    min_share: float = DEFAULT_MIN_SHARE,
) -> FrameContent:
    """The true parts held by every ellipsoid of a frame, and its bridging ellipsoids.

    Args:
        labels: int array, ellipsoid id per voxel (-1 for none), e.g.
            :attr:`DecompositionResult.labels`.
        truth: int array of the same shape, true part id per voxel (-1 for none).
        occupied: boolean array of the same shape, the occupied voxels (the only ones counted).
        n_ellipsoids: number of ellipsoids (ids ``0 .. n_ellipsoids - 1``; one with no voxel
            gets an empty entry).
        joints: ``(parent, child)`` true part ids of every true joint; any other pair of
            distinct parts is unjoined.
        min_share: the least fraction of each part's occupied voxels that an ellipsoid holds
            to bridge the two, in (0, 1].

    Returns:
        The :class:`FrameContent`.

    Raises:
        ValueError: on arrays of different shapes, a negative ``n_ellipsoids``, a label outside
            ``-1 .. n_ellipsoids - 1``, or ``min_share`` outside (0, 1].
    """
    lab, tru, occ = np.asarray(labels), np.asarray(truth), np.asarray(occupied, dtype=bool)
    if not lab.shape == tru.shape == occ.shape:
        raise ValueError(
            f"labels, truth and occupied must have one shape, got {lab.shape!r}, "
            f"{tru.shape!r}, {occ.shape!r}"
        )
    if int(n_ellipsoids) != n_ellipsoids or n_ellipsoids < 0:
        raise ValueError(f"n_ellipsoids must be an integer >= 0, got {n_ellipsoids!r}")
    if not 0.0 < min_share <= 1.0:
        raise ValueError(f"min_share must be in (0, 1], got {min_share!r}")
    ell = lab[occ].astype(np.int64)
    part = tru[occ].astype(np.int64)
    if ell.size and (ell.min() < -1 or ell.max() >= n_ellipsoids):
        raise ValueError(
            f"labels must be in -1 .. {n_ellipsoids - 1}, got {int(ell.min())} .. {int(ell.max())}"
        )
    parent = {int(child): int(par) for par, child in joints}
    joined = {frozenset(pair) for pair in parent.items()}

    def ancestors(part_id: int) -> set[int]:
        found = set()
        while part_id in parent and parent[part_id] not in found:
            part_id = parent[part_id]
            found.add(part_id)
        return found

    part_ids, part_index = np.unique(part[part >= 0], return_inverse=True)
    part_size = np.bincount(part_index, minlength=len(part_ids))
    ell_size = np.bincount(ell[ell >= 0], minlength=n_ellipsoids)
    both = (ell >= 0) & (part >= 0)
    # (ellipsoid, part) contingency of the voxels with both labels.
    table = np.zeros((n_ellipsoids, len(part_ids)), dtype=np.int64)
    np.add.at(table, (ell[both], np.searchsorted(part_ids, part[both])), 1)
    contents = []
    for e in range(n_ellipsoids):
        held = np.flatnonzero(table[e])
        held = held[np.lexsort((part_ids[held], -table[e, held]))]
        shares = tuple(
            PartShare(
                int(part_ids[j]),
                int(table[e, j]),
                float(table[e, j] / ell_size[e]),
                float(table[e, j] / part_size[j]),
            )
            for j in held
        )
        big = sorted(s.part for s in shares if s.of_part >= min_share)
        bridges = tuple(
            (a, b)
            for i, a in enumerate(big)
            for b in big[i + 1 :]
            if frozenset((a, b)) not in joined
        )
        across = tuple(
            (a, b) for a, b in bridges if a not in ancestors(b) and b not in ancestors(a)
        )
        outside = int(ell_size[e]) - int(table[e].sum())
        contents.append(
            EllipsoidContent(
                e,
                int(ell_size[e]),
                outside / int(ell_size[e]) if ell_size[e] else 0.0,
                shares,
                bridges,
                across,
            )
        )
    n_parts = len(part_ids)
    return FrameContent(
        tuple(contents),
        n_parts,
        sum(1 for c in contents if c.bridges),
        sum(1 for c in contents if c.across_branches),
        n_ellipsoids / n_parts if n_parts else math.nan,
    )
