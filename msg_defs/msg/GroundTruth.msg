# Ground truth of a synthetic scene at one capture instant (written by `vgd synth` on
# `ground_truth`). A voxel's true label is the id of the first part (in array order) whose
# solid contains the voxel centre, or none.

# stamp: the capture stamp of the images it describes; frame_id: the world frame.
std_msgs/Header header

# Name of the scene (e.g. "dancer").
string scene

# True while only the static background is in view (object not yet entered).
bool background_only

GroundTruthPart[] parts
