# One ellipsoid of the Volume Geometric Decomposition: a candidate rigid part.
# All vectors are in the frame of the enclosing message's header (the world frame).

# Index of the ellipsoid within its EllipsoidArray (0, 1, ...). Not stable across frames:
# the loose-limbed model assigns stable part ids.
uint32 id

# Index of the connected object the ellipsoid belongs to (separate objects, e.g. a dog and
# a ball, have different groups).
uint32 group

# Centre, metres.
geometry_msgs/Point center

# Principal semi-axes as vectors (unit direction x semi-axis length, metres), longest first;
# (axis_a, axis_b, axis_c) is a right-handed frame.
geometry_msgs/Vector3 axis_a
geometry_msgs/Vector3 axis_b
geometry_msgs/Vector3 axis_c

# Orientation of the ellipsoid's body frame (x along axis_a, y along axis_b, z along axis_c).
geometry_msgs/Quaternion orientation

# Semi-axis lengths a >= b >= c, metres (the norms of axis_a, axis_b, axis_c).
geometry_msgs/Vector3 semi_axes

# Number of occupied voxels assigned to this ellipsoid.
uint32 n_voxels

# Fraction of grid cells inside the ellipsoid that are not occupied, in [0, 1].
float32 empty_ratio
