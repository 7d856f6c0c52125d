# The fine-grid profile: 1.6 cm voxels (128³ over the default 2 m cube) instead of 3.1 cm (64³).
# Use it alone, in place of vgd.yaml: every parameter not named here takes its default, which is
# the value in vgd.yaml (`vgd run BAG --out OUT --config config/vgd_fine.yaml`;
# `ros2 run vgd_ros <node> --ros-args --params-file config/vgd_fine.yaml`).
#
# What it buys and costs (README, "The Loose-Limbed model over time"): a better decomposition
# and model on the human scenes (dancer: per-frame ARI 0.73 → 0.80, 73 → 43 identity switches,
# tree-edit distance at the last frame 13 → 7), at under half the frame rate of `vgd run`
# (10.6 → 4.3 frames/s on the demo's dancer, same run: decomposition 9 → 60 ms, model 16 → 26
# ms, fusion 3.5 → 13 ms a frame).
#
# The counts of voxels are scaled by 8 so that they name the same volumes as the defaults; the
# other parameters are in metres, radians or ratios and stay.

/**/occupancy_fusion:
  ros__parameters:
    resolution: 0.015625

/**/decomposition:
  ros__parameters:
    # the defaults' 10 voxels of 3.1 cm; 40 and 60 gave more and noisier parts; 120 fewer identity
    # switches (dancer / protocol / dog_man 32 / 134 / 35 against 43 / 307 / 55) but a protocol
    # model ARI below the per-frame one (README)
    decomposition.min_voxels: 80

/**/loose_limbed_model:
  ros__parameters:
    # the defaults' 40 voxels of 3.1 cm; 160: tree-edit distance dancer 10, protocol 16 (7, 14)
    model.fragment_voxels: 320
