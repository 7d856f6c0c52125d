"""Which voxels are neighbours, and which labelled regions of a voxel array touch."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from vgd_ros.core.decomposition import label_kernels

__all__ = ["contacts", "half_neighbour_offsets", "neighbour_offsets"]


@lru_cache(maxsize=3)
def neighbour_offsets(connectivity: int) -> np.ndarray:
    """(K, 3) integer neighbour offsets of the given connectivity (the origin excluded);
    read-only, shared between calls."""
    d = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    order = np.abs(d).sum(axis=1)
    max_order = {6: 1, 18: 2, 26: 3}[connectivity]
    offsets = d[(order >= 1) & (order <= max_order)]
    offsets.flags.writeable = False
    return offsets


@lru_cache(maxsize=3)
def half_neighbour_offsets(connectivity: int) -> np.ndarray:
    """The lexicographically positive half of :func:`neighbour_offsets` (each voxel pair once);
    read-only, shared between calls."""
    offsets = neighbour_offsets(connectivity)
    half = offsets[[tuple(o) > (0, 0, 0) for o in offsets]]
    half.flags.writeable = False
    return half


def contacts(
    flat_labels: np.ndarray, idx: np.ndarray, shape: tuple[int, ...], connectivity: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of labels whose voxels are neighbours, on C-order flat labels of an array of
    ``shape`` whose border is unlabelled (``idx`` = flat indices of the labelled voxels).

    Returns ``(pairs, counts, midpoints)``: (K, 2) label pairs ``a < b`` in lexicographic
    order, (K,) neighbouring voxel pairs of each, (K, 3) mean of their midpoints in the array's
    voxel indices."""
    # Half of the neighbourhood (lexicographically positive offsets) visits each pair once.
    return label_kernels.contacts(
        flat_labels,
        np.asarray(idx, dtype=np.int64),
        half_neighbour_offsets(connectivity),
        np.array(shape, dtype=np.int64),
    )
