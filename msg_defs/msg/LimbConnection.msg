# One connection (edge) of the Loose-Limbed model: a joint between two parts.

# Stable ids (LimbPart.id) of the two parts, part_a < part_b.
uint32 part_a
uint32 part_b

# The joint centre in part_a's body frame and in part_b's body frame, metres. For a real
# joint both map to the same world point.
geometry_msgs/Point joint_in_a
geometry_msgs/Point joint_in_b

# The joint centre in the world frame at this stamp, metres.
geometry_msgs/Point joint_world

# Distance between the joint centre mapped through part_a and through part_b at the latest frame
# both parts were observed, metres (how well the two parts rotate about one point).
float64 joint_residual

# Pairwise potential: the relative pose of part_b's body frame in part_a's body frame,
# mean and 6x6 covariance (row-major, x, y, z, rotation about x, y, z, all along part_a's body
# axes; metres, radians).
geometry_msgs/PoseWithCovariance relative_pose

# Probability that the connection is real, in [0, 1].
float64 probability

# Number of frames in which the connection was observed.
uint32 observation_count
