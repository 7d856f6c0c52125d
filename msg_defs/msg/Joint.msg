# A joint between two ellipsoids whose voxels touch. Vectors in the world frame.

# Index of the joint within its JointArray (0, 1, ...).
uint32 id

# Ids of the two ellipsoids (Ellipsoid.id of the matching EllipsoidArray), ellipsoid_a < ellipsoid_b.
uint32 ellipsoid_a
uint32 ellipsoid_b

# Joint position, metres: the mean of the midpoints of the touching voxel pairs.
geometry_msgs/Point position

# Vectors from the joint to the centre of ellipsoid_a (v1) and of ellipsoid_b (v2), metres.
geometry_msgs/Vector3 v1
geometry_msgs/Vector3 v2

# Number of neighbouring voxel pairs between the two ellipsoids.
uint32 n_contacts
