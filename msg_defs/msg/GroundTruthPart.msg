# Ground truth of one rigid part of a synthetic scene (written by `vgd synth`).

# Part id, unique within the scene, stable over frames; also its value in label volumes.
uint32 id

# Human-readable name (e.g. "left_thigh", "ball").
string name

# Index of the object (person, dog, ball) the part belongs to.
uint32 object_id

# Id of the parent part in the kinematic tree; equal to `id` for a root.
uint32 parent_id

# Solid shape in the part's body frame: SHAPE_CAPSULE (a segment from -half_length to
# +half_length along body x, swept by a sphere of `radii.x`, scaled along body y and z by
# radii.y / radii.x and radii.z / radii.x), SHAPE_SUPERQUADRIC (semi-axes radii, exponent
# `exponent_axial` along x and `exponent_section` for the y-z cross-section, as in Barr's
# superquadrics), SHAPE_SPHERE (radius radii.x).
uint8 SHAPE_CAPSULE=0
uint8 SHAPE_SUPERQUADRIC=1
uint8 SHAPE_SPHERE=2
uint8 shape
float64 half_length
geometry_msgs/Vector3 radii
float64 exponent_axial
float64 exponent_section

# Pose of the part's body frame in the world frame, metres.
geometry_msgs/Pose pose

# Position of the joint with the parent part in the world frame, metres (the part's centre
# for a root).
geometry_msgs/Point joint_position
