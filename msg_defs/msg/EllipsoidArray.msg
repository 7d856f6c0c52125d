# The ellipsoids of one frame, published on `ellipsoids`. Published for every occupancy
# grid, possibly empty, with the same stamp as the matching JointArray.

# stamp: capture stamp of the source images; frame_id: the world frame.
std_msgs/Header header

# Edge length of the voxels the decomposition ran on, metres (joint tolerances are in voxels).
float64 voxel_size

Ellipsoid[] ellipsoids
