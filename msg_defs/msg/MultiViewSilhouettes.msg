# One synchronized set of foreground probability images, published on `silhouettes`.

# stamp: the capture stamp of the set (the stamp of the synchronized source images);
# frame_id: the world frame of the rig calibration.
std_msgs/Header header

# Cameras in this set, same order as `silhouettes`. A subset of the rig's cameras.
string[] camera_names

# Capture stamp of each camera's source image (may differ from header.stamp by the
# synchronizer's tolerance), same order.
builtin_interfaces/Time[] source_stamps

# Foreground probability per pixel, one image per camera, same size as its CameraInfo.
# Encoding mono8 (P(foreground) x 255) or 32FC1 (P in [0, 1]); header.frame_id is the
# camera's optical frame.
sensor_msgs/Image[] silhouettes
