"""Where the parts' voxels touch: the contacts behind the model's connections and objects.

Two parts are in contact in a frame when a voxel of one is a 26-neighbour of a voxel of the
other (the decomposition's rule for its joints, here applied to the model's own labels). The
contact point of a pair is the mean of the midpoints of its touching voxel pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgd_ros.core.model.kernels import touching_voxels

__all__ = ["Contacts", "count_pairs", "label_contacts", "objects", "spanning_forest"]

# Largest bounding box of one frame's voxels, in cells (a 400³ box).
_MAX_GRID_CELLS = 64_000_000
# Half of the 26-neighbourhood: each touching pair is found once.
_HALF_NEIGHBOURHOOD = np.array(
    [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) > (0, 0, 0)
    ],
    dtype=np.int64,
)


@dataclass(frozen=True)
class Contacts:
    """The label pairs of one frame whose voxels touch.

    Attributes:
        pairs: (m, 2) label pairs, ``a < b``, sorted.
        counts: (m,) touching voxel pairs of each.
        points: (m, 3) mean midpoint of those voxel pairs, metres.
    """

    pairs: np.ndarray
    counts: np.ndarray
    points: np.ndarray

    def as_dict(self) -> dict[tuple[int, int], np.ndarray]:
        """``{(a, b): contact point}``."""
        return {(int(a), int(b)): p for (a, b), p in zip(self.pairs, self.points)}


def label_contacts(points: np.ndarray, labels: np.ndarray, voxel_size: float) -> Contacts:
    """The touching label pairs of voxels on one lattice.

    Args:
        points: (n, 3) voxel centres of one grid, metres.
        labels: (n,) label of each voxel; negative labels take no part.
        voxel_size: the grid's voxel edge, metres.
    """
    keep = labels >= 0
    pts, lab = points[keep], labels[keep].astype(np.int64)
    empty = Contacts(np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))
    if len(pts) == 0:
        return empty
    # The voxels' cells in their bounding box, with one voxel of padding.
    ijk = np.rint((pts - pts.min(axis=0)) / voxel_size).astype(np.int64) + 1
    shape = tuple(int(s) for s in ijk.max(axis=0) + 2)
    if int(np.prod(shape)) > _MAX_GRID_CELLS:
        raise ValueError(f"voxels span a {shape} box, over {_MAX_GRID_CELLS} cells")
    ia, ib = touching_voxels(ijk, lab, np.array(shape, dtype=np.int64), _HALF_NEIGHBOURHOOD)
    if len(ia) == 0:
        return empty
    la, lb = lab[ia], lab[ib]
    lo, hi = np.minimum(la, lb), np.maximum(la, lb)
    pairs, counts, inverse = count_pairs(lo, hi)
    midpoints = 0.5 * (pts[ia] + pts[ib])
    sums = np.zeros((len(pairs), 3))
    np.add.at(sums, inverse, midpoints)
    return Contacts(pairs, counts, sums / counts[:, None])


def count_pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct ``(a, b)`` pairs of two (n,) non-negative int arrays, sorted.

    Returns:
        ``(pairs, counts, inverse)``: (m, 2) pairs, (m,) occurrences of each, (n,) the pair of
        each input row.
    """
    span = int(b.max()) + 1 if len(b) else 1
    keys, inverse, counts = np.unique(
        a.astype(np.int64) * span + b, return_inverse=True, return_counts=True
    )
    return np.stack([keys // span, keys % span], axis=1), counts, inverse


def objects(labels: list[int], pairs: np.ndarray) -> dict[int, int]:
    """The connected object of each label over the contact pairs: ``{label: object index}``,
    objects numbered 0, 1, ... in the order of their smallest label."""
    forest = _Forest(labels)
    for a, b in pairs.tolist():
        if a in forest.parent and b in forest.parent:
            forest.join(a, b)
    roots = sorted({forest.root(label) for label in labels})
    number = {r: i for i, r in enumerate(roots)}
    return {label: number[forest.root(label)] for label in labels}


def spanning_forest(nodes: set[int], edges: list[tuple[int, tuple[int, int]]]) -> list:
    """Kruskal's maximum spanning forest: ``edges`` are ``(weight, (a, b))``; the heaviest are
    taken first (ties: the lower ids), each if it joins two trees. Returns the taken pairs,
    sorted."""
    forest = _Forest(nodes)
    return sorted(
        key for _, key in sorted(edges, key=lambda e: (-e[0], e[1])) if forest.join(*key)
    )


class _Forest:
    """Union-find over integer labels; a tree is named by its smallest label."""

    def __init__(self, labels) -> None:
        self.parent = {label: label for label in labels}

    def root(self, x: int) -> int:
        while self.parent[x] != x:
            self.parent[x] = self.parent[self.parent[x]]
            x = self.parent[x]
        return x

    def join(self, a: int, b: int) -> bool:
        """Join the trees of ``a`` and ``b``; False if they were one already."""
        ra, rb = self.root(a), self.root(b)
        if ra == rb:
            return False
        self.parent[max(ra, rb)] = min(ra, rb)
        return True
