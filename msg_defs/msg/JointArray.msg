# The joints of one frame, published on `joints` with the same stamp as the EllipsoidArray.

# stamp: capture stamp of the source images; frame_id: the world frame.
std_msgs/Header header

Joint[] joints
