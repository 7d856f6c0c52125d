"""Stage 2, behind the ``occupancy_fusion`` node: foreground sets to a voxel occupancy grid.

Franco & Boyer's Bayesian fusion (:mod:`.occupancy`): every voxel's probability of being occupied
given the foreground probabilities where it projects in each camera, computed in log space from
voxel-to-pixel tables built once per calibration; the compiled gathers live in :mod:`.kernels`.
"""

from vgd_ros.core.fusion.occupancy import FusionParams, OccupancyFusion, grid_from_bounds

__all__ = ["FusionParams", "OccupancyFusion", "grid_from_bounds"]
