# The fine-grid profile: 1.6 cm voxels (128³ over the default 2 m cube) instead of 3.1 cm (64³).
# Use it alone, in place of vgd.yaml: every parameter not named here takes its default, which is
# the value in vgd.yaml (`vgd run BAG --out OUT --config config/vgd_fine.yaml`;
# `ros2 run vgd_ros <node> --ros-args --params-file config/vgd_fine.yaml`).
#
# What it buys and costs (README, "The Loose-Limbed model over time"): a better decomposition
# and model on the human scenes (dancer: per-frame ARI 0.73 → 0.80, 75 → 44 identity switches,
# tree-edit distance at the last frame 11 → 6), at under half the frame rate of `vgd run`
# (4.1-4.3 against 10.6 frames/s on the demo's dancer, same run: decomposition 44 against 6.7
# ms, model 26 against 16 ms, fusion 14 against 3.5 ms a frame, and the bag's 8 times larger
# grids to read and write).
# Evaluate such a run with the same file: `vgd eval OUT --config config/vgd_fine.yaml` (eval
# re-runs the decomposition and the model on the recorded grids, and warns when its config does
# not reproduce the run's ellipsoids).
#
# The counts of voxels are scaled by 8 so that they name the same volumes as the defaults. The
# other parameters are in metres, radians or ratios, except four in voxels that stay on purpose:
# `decomposition.min_semi_axis` and `extent_padding` (half a voxel: the discretisation, whatever
# its size), `voxel_labels.reach_voxels` (one step across a cut; two gave the same model ARI on
# the dancer and 0.002 less on the protocol) and `fusion.chunk_voxels` (sized for the L2 cache).

/**/occupancy_fusion:
  ros__parameters:
    resolution: 0.015625

/**/decomposition:
  ros__parameters:
    # the defaults' 10 voxels of 3.1 cm; 40 and 60 gave more and noisier parts; 120 fewer identity
    # switches (dancer / protocol / dog_man 32 / 134 / 35 against 43 / 307 / 55, with
    # `confirm_frames` 3) but a protocol
    # model ARI below the per-frame one (README)
    decomposition.min_voxels: 80

/**/loose_limbed_model:
  ros__parameters:
    # the defaults' 40 voxels of 3.1 cm; 160 raised the tree-edit distance (dancer 10, protocol 16
    # against 7, 14, with `confirm_frames` 3)
    model.fragment_voxels: 320
