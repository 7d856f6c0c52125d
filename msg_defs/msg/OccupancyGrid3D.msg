# A regular voxel grid of occupancy probabilities, published on `occupancy`.

# stamp: capture stamp of the source images; frame_id: the world frame.
std_msgs/Header header

# Centre of voxel (0, 0, 0) in the world frame, metres. The grid is axis-aligned with the
# world frame: voxel (ix, iy, iz) has centre origin + resolution * (ix, iy, iz).
geometry_msgs/Point origin

# Edge length of a voxel, metres. Positive and finite.
float64 resolution

# Number of voxels along x, y and z.
uint32 size_x
uint32 size_y
uint32 size_z

# Occupancy probability at or above which a voxel is considered occupied, in [0, 1].
float32 threshold

# P(voxel occupied | all views), in [0, 1], size_x * size_y * size_z values.
# Memory order: x varies fastest, then y, then z:
#   index = ix + size_x * (iy + size_y * iz)
float32[] probability
