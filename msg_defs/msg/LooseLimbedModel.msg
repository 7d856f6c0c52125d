# The Loose-Limbed probabilistic model of all objects in view, refined over time.
# Published on `loose_limbed_model`, latched (reliable, transient local, depth 1).

# stamp: capture stamp of the latest source images; frame_id: the world frame.
std_msgs/Header header

# Number of frames integrated so far.
uint32 frame_count

LimbPart[] parts
LimbConnection[] connections
