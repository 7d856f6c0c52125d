"""Stage 3, behind the ``decomposition`` node: an occupancy grid to ellipsoids and joints.

The Volume Geometric Decomposition of Simas et al. (2013), section 5 (:mod:`.vgd`): ellipsoids
grown from the mode of each connected component until they would enclose too much empty space,
and joints where the voxels of two ellipsoids touch; one ellipsoid's fit, grid cells and empty
ratio (the validity criterion) in :mod:`.ellipsoids`. The per-voxel loops are compiled: an
ellipsoid's fit, inside tests and growth in :mod:`.ellipsoid_kernels`, the component search,
seed and loops over labels in :mod:`.label_kernels`.
"""

from vgd_ros.core.decomposition.vgd import DecompositionParams, decompose, find_joints

__all__ = ["DecompositionParams", "decompose", "find_joints"]
