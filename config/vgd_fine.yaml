# The fine-grid profile: 1.6 cm voxels (128³ over the default 2 m cube) instead of 3.1 cm (64³).
# Use it alone, in place of vgd.yaml: every parameter not named here takes its default, which is
# the value in vgd.yaml (`vgd run BAG --out OUT --config config/vgd_fine.yaml`;
# `ros2 run vgd_ros <node> --ros-args --params-file config/vgd_fine.yaml`).
#
# It costs under half the frame rate of `vgd run` (docs/performance.md) and the bag's 8 times
# larger grids; what it buys is measured in docs/quality.md.
# Evaluate such a run with the same file: `vgd eval OUT --config config/vgd_fine.yaml` (eval
# re-runs the decomposition and the model on the recorded grids, and warns when its config does
# not reproduce the run's ellipsoids).
#
# The counts of voxels are scaled by 8 so that they name the same volumes as the defaults. The
# other parameters are in metres, radians or ratios, except some in voxels that stay on purpose:
# `decomposition.min_semi_axis` and `extent_padding` (half a voxel: the discretisation, whatever
# its size), the model's `min_semi_axis_voxels`, `merge_translation_voxels` and
# `split_cut_spread` (the cut's jitter, a voxel or two whatever its size) and
# `fusion.chunk_voxels` (sized for the L2 cache).

/**/occupancy_fusion:
  ros__parameters:
    resolution: 0.015625

/**/decomposition:
  ros__parameters:
    # the defaults' 10 voxels of 3.1 cm (40 and 60 gave more and noisier parts)
    decomposition.min_voxels: 80
    # the defaults' 30 and 20 voxels; a slice's branch is an area: 3 voxels of 3.1 cm are 12 of
    # 1.6 cm
    decomposition.absorb_voxels: 240
    decomposition.narrowing_min_voxels: 160
    decomposition.branch_min_voxels: 12

/**/loose_limbed_model:
  ros__parameters:
    # the defaults' 15, 5 and 30 voxels of 3.1 cm: the same volumes
    model.new_part_voxels: 120
    model.min_fit_voxels: 40
    model.split_piece_voxels: 240
