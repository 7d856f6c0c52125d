# Intrinsics and extrinsics of a static multi-camera rig. Published latched
# (reliable, transient local, depth 1) on `rig_calibration`.

# stamp: when the calibration became valid; frame_id: the world frame (REP 103, z up)
# in which the camera poses below are expressed.
std_msgs/Header header

# Camera names, also the prefixes of their topics (`<name>/image_raw`). Unique.
string[] camera_names

# One CameraInfo per camera, same order as camera_names: image size (pixels), K (3x3
# row-major, pixels), distortion model and coefficients (plumb_bob: 5, rational_polynomial: 8).
# Its header.frame_id names the camera's optical frame (z forward, x right, y down).
sensor_msgs/CameraInfo[] camera_infos

# Pose of each camera's optical frame in the world frame (header.frame_id), same order:
# position in metres, orientation as a unit quaternion. A world point X maps to the camera
# frame as x_cam = R^T (X - position), with R the rotation of `orientation`.
geometry_msgs/Pose[] camera_poses

# What the cameras' `<name>/image_raw` topics carry: colour (or grey) frames to be segmented
# against a background model, or images that are already silhouettes (mono8, 0 = background,
# 255 = foreground; grey values are probabilities x 255).
uint8 IMAGE_KIND_FRAMES=0
uint8 IMAGE_KIND_SILHOUETTES=1
uint8 image_kind

# Images stamped before this instant show only the static background (no object in view):
# a background model may learn from them. Zero when no such frames exist.
builtin_interfaces/Time background_until
