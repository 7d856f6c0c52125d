# One part (node) of the Loose-Limbed model: a rigid body tracked over frames.

# Stable id of the part: the same physical part keeps its id across frames.
uint32 id

# Index of the connected object the part belongs to.
uint32 group

# Shape of the part in its own body frame: semi-axis lengths a >= b >= c along the body
# x, y, z axes, metres.
geometry_msgs/Vector3 semi_axes

# Belief over the pose of the body frame in the world frame: mean and 6x6 covariance
# (row-major, order x, y, z, rotation about x, y, z; metres and radians).
geometry_msgs/PoseWithCovariance pose

# Linear velocity of the part's centre in the world frame, metres per second.
geometry_msgs/Vector3 velocity

# Number of frames in which the part was observed.
uint32 observation_count

# Number of consecutive frames, up to this one, in which the part was not observed.
uint32 frames_missing

# True while the part is new and not yet confirmed (seen in fewer frames than the model's
# confirm_frames): a tracker may wait for it to clear. A tentative part may vanish at its first
# frame without voxels; a confirmed one keeps its id.
bool tentative

# Ids (Ellipsoid.id) of the ellipsoids of the same stamp's EllipsoidArray whose voxels this part
# holds most of: the frame's decomposition pieces the part explains.
uint32[] ellipsoid_ids
