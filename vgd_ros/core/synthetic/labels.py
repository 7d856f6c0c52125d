"""Exact true part labels of points and voxels from the ground truth.

The rule (``vgd_msgs/GroundTruth``): a point's label is the id of the first part, in the order of
``GroundTruthFrame.parts``, whose closed solid contains it; -1 if none does.
"""

from __future__ import annotations

import numpy as np

from vgd_ros.core.synthetic.skeleton import GroundTruthFrame
from vgd_ros.core.types import GridGeometry

__all__ = ["ground_truth_labels", "label_points"]


def label_points(gt: GroundTruthFrame, points: np.ndarray) -> np.ndarray:
    """True part id of each of the (N, 3) world points (metres), int32 (N,), -1 for none."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    labels = np.full(len(pts), -1, dtype=np.int32)
    for part in gt.parts:
        lo, hi = part.world_bounds()
        cand = np.flatnonzero((labels < 0) & np.all((pts >= lo) & (pts <= hi), axis=1))
        if cand.size:
            inside = part.contains(pts[cand])
            labels[cand[inside]] = part.id
    return labels


def ground_truth_labels(gt: GroundTruthFrame, geometry: GridGeometry) -> np.ndarray:
    """True part id of every voxel centre of a grid.

    Args:
        gt: the ground truth of one frame.
        geometry: the voxel grid (world frame).

    Returns:
        int32 array of shape ``geometry.shape`` indexed ``[ix, iy, iz]``: the id of the first part
        containing the voxel centre, -1 for none.
    """
    labels = np.full(geometry.shape, -1, dtype=np.int32)
    origin = np.asarray(geometry.origin, dtype=float)
    res = float(geometry.resolution)
    shape = np.array(geometry.shape)
    for part in gt.parts:
        lo, hi = part.world_bounds()
        # Only the voxels whose centres fall in the part's world box need testing.
        i0 = np.maximum(np.ceil((lo - origin) / res - 1e-9).astype(int), 0)
        i1 = np.minimum(np.floor((hi - origin) / res + 1e-9).astype(int) + 1, shape)
        if np.any(i1 <= i0):
            continue
        axes = [np.arange(i0[k], i1[k]) for k in range(3)]
        ix, iy, iz = np.meshgrid(*axes, indexing="ij")
        block = labels[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]]
        free = block < 0
        if not np.any(free):
            continue
        idx = np.stack([ix[free], iy[free], iz[free]], axis=1)
        inside = part.contains(geometry.centers(idx))
        sel = tuple(idx[inside].T)
        labels[sel] = part.id
    return labels
