# Default parameters of the vgd_ros nodes, in the standard ROS 2 params-file form.
# The same file drives the offline runner: `vgd run BAG --config config/vgd.yaml`.
# Nodes: `ros2 run vgd_ros <node> --ros-args --params-file config/vgd.yaml`.
# Every parameter is documented where it is defined (the settings dataclasses); the comments
# below repeat that documentation, shortened.
# Keys are `/**/<node>`, so the parameters reach each node in whatever namespace it runs
# (`vgd graph --ros-args -r __ns:=/lab`); a plain `<node>:` matches only the root namespace.

/**/camera_ingest:
  ros__parameters:
    # world frame expected in the rig calibration: a calibration whose header.frame_id is empty or
    # another frame is rejected (logged once per frame); empty = accept the calibration's frame,
    # whatever it is. The default is the frame that `vgd synth` and `vgd import` write.
    frame_id: world
    # seconds between health checks: a warning while no valid rig calibration has arrived, and the
    # check for silent cameras and cameras that drop frames
    health_period_s: 5.0
    # a camera that delivers this fraction fewer images than the busiest camera over a health
    # period (or whose images the synchronizer cannot match at this rate) is reported as dropping
    # frames
    drop_warning_fraction: 0.3
    # seconds without any image (steady clock, also under sim time) after which the synchronizer
    # emits the sets it would form if no image came any more, as `vgd run` does at the end of a bag
    # (0: never; else at least 0.05). With jittered stamps the newest set waits for images that
    # could still give it a smaller spread: without the flush the last capture instant before the
    # cameras stop (a bag ends, a pause) never comes out. A stall of the images this long in
    # mid-stream flushes too; an image arriving after it that would have made a better set is
    # then dropped as late
    idle_flush_s: 1.0
    # names of the cameras this stage serves; empty = every camera of the rig
    # ingest.cameras: [cam00, cam01]
    # messages kept per camera while waiting for a set (synchronizer queue)
    ingest.queue_size: 10
    # largest stamp spread accepted within a set, seconds; 0 = no limit
    ingest.max_interval_s: 0.0
    # a camera whose stamps lag the newest stamp by more than this many seconds is left out of the
    # sets until it speaks again; 0 = always wait for all
    ingest.silent_timeout_s: 1.0
    # fewest cameras a set may have in that mode
    ingest.min_cameras: 2
    # `"gaussian"`, `"mog2"` or `"knn"`
    ingest.background.method: gaussian
    # frames that `BackgroundModel.update` learns before it segments
    ingest.background.learn_frames: 20
    # estimate and undo a global per-channel gain on every frame
    ingest.background.gain_compensation: true
    # the estimated gain is clipped to [1 / this, this]
    ingest.background.max_gain_change: 2.0
    # Mahalanobis distance at which f = 0.5 (gaussian)
    ingest.background.d_half: 3.5
    # logistic slope per unit of distance (gaussian)
    ingest.background.slope: 2.0
    # noise floor added in quadrature to the learned standard deviation, grey levels (gaussian);
    # covers quantisation and the noise that a few frames underestimate
    ingest.background.min_sigma: 3.0
    # MOG2's `varThreshold` (squared Mahalanobis distance)
    ingest.background.var_threshold: 16.0
    # KNN's `dist2Threshold` (squared distance, grey levels²)
    ingest.background.dist2_threshold: 400.0
    # let MOG2 / KNN label shadows
    ingest.background.detect_shadows: true
    # probability given to shadow pixels (mog2, knn)
    ingest.background.shadow_probability: 0.0
    # OpenCV learning rate while segmenting (mog2, knn); 0 freezes the model as the gaussian one
    # is, -1 lets OpenCV adapt
    ingest.background.learning_rate: 0.0

/**/occupancy_fusion:
  ros__parameters:
    # world frame of the grid bounds, expected in the rig calibration: a calibration whose
    # header.frame_id is empty or another frame is rejected (logged once per frame), since the grid
    # would be laid out in the wrong frame; empty = accept the calibration's frame, whatever it is.
    # As camera_ingest's frame_id
    frame_id: world
    # silhouette topics to fuse; with several (one camera_ingest per camera host) their sets are
    # synchronized by stamp first
    inputs: [silhouettes]
    # lower corner of the capture volume in the world frame, metres (x, y, z)
    grid_min: [-1.0, -1.0, 0.0]
    # upper corner of the capture volume in the world frame, metres (x, y, z)
    grid_max: [1.0, 1.0, 2.0]
    # voxel edge length, metres
    resolution: 0.03125
    # largest stamp spread between the input streams' sets, seconds
    max_interval_s: 0.01
    # an input whose stamps lag the newest stamp by more than this many seconds is left out of
    # the sets until it speaks again (a camera host down); 0 = always wait for every input
    silent_timeout_s: 1.0
    # seconds between health checks: a warning while no valid rig calibration has arrived, and
    # the check for silent inputs
    health_period_s: 5.0
    # P_D, probability that an occupied voxel's pixel is foreground, in (0, 1): high, as a missed
    # detection is rare
    fusion.p_detection: 0.99
    # P_FA, probability that an empty voxel's pixel is foreground, in (0, 1), below `p_detection`.
    # High: an empty voxel near the object often lies in its visual cone and projects onto its
    # silhouette, so a foreground pixel says little while a background one vetoes: the grid
    # approaches the visual hull
    fusion.p_false_alarm: 0.5
    # probability at or above which a voxel counts as occupied (recorded in the grid); 0.9 needs
    # at least 4 foreground views and none in background up to 8 cameras (binary silhouettes)
    fusion.threshold: 0.9
    # what a camera contributes to a voxel outside its image or behind it: `"ignore"` (nothing,
    # DESIGN §4.1) or `"empty"` (a background observation, which carves everything outside the
    # camera's field of view)
    fusion.outside_view: ignore
    # voxels seen by fewer cameras of the rig get probability 0: a single view does not localise
    # anything in depth
    fusion.min_views: 2
    # voxels fused per chunk; sized so the chunk's buffers stay in L2 cache
    fusion.chunk_voxels: 32768
    # gather and sum with the compiled kernel; false runs the numpy reference path (bit-identical
    # output, 4 to 5 times slower)
    fusion.compiled: true

/**/decomposition:
  ros__parameters:
    # neighbourhood of the BFS searches (connected components, ellipsoid expansion) and of the
    # joint contacts: 6, 18 or 26
    decomposition.connectivity: 26
    # minimum number of occupied voxels an ellipsoid must enclose to be accepted as a part (step
    # d); the paper's 15 would keep the hands and feet of the 64³ grid from being parts
    decomposition.min_voxels: 10
    # largest accepted fraction of the grid cells inside an ellipsoid that are not occupied by any
    # object; an expansion step that exceeds it ends the expansion and the last valid ellipsoid is
    # kept (step c)
    decomposition.max_empty_ratio: 0.3
    # expansion steps without growth after which the expansion stops (step c)
    decomposition.patience: 3
    # semi-axis length of the covariance fit (step c.1) is `sigma_scale * sqrt(eigenvalue)`, in
    # voxels
    decomposition.sigma_scale: 2.23606797749979
    # minimal semi-axis length, voxels (step c.2 threshold and lower bound of every final semi-
    # axis)
    decomposition.min_semi_axis: 0.5
    # added to each half extent of eq. (1), voxels
    decomposition.extent_padding: 0.5
    # which of several equally frequent coordinates is the per-axis mode of a component (step b):
    # `"lowest"`, `"middle"` (the median of the tied values, rounding down) or `"highest"`
    decomposition.mode_tie_break: middle
    # centre of the adjusted ellipsoid of eq. (1)-(2): `"extent"` (midpoint of the voxels' extent
    # along each principal axis) or `"mean"` (the voxels' mean, step c.1)
    decomposition.center: mean
    # after the decomposition, move the boundary between every two touching ellipsoids to the
    # narrowest cross-section between their centres, then refit both
    decomposition.move_cuts: true
    # radius of the tube in which move_cuts counts a slice's voxels, times the middle semi-axis
    # of the thinner of the two ellipsoids
    decomposition.cut_radius_scale: 1.0
    # how much narrower than the widest slice on either side the narrowest must be (fraction)
    # for move_cuts to move a cut there
    decomposition.cut_min_depth: 0.1

/**/loose_limbed_model:
  ros__parameters:
    # an ellipsoid array waits this long (stamp time) for its joint array, and a frame's model for
    # its labelled voxels
    pair_timeout_s: 1.0
    # also subscribe to the decomposition's `labelled_voxels` (paired by stamp with the frame's
    # model) and publish `part_voxels`, the part of every occupied voxel refined by the parts'
    # motion (`voxel_labels`). The model never waits for the voxels; false: no subscription, no
    # part voxels, no warning that none arrive
    part_voxels: true
    # earlier frames whose labels vote (3; 0: the labels pass through unchanged)
    voxel_labels.history_frames: 3
    # a voxel may take a part that labels a voxel within this many steps of the 6-neighbourhood
    # (1: only across the cut it lies on)
    voxel_labels.reach_voxels: 1
    # votes a part needs above the voxel's current label to take it (1); a voxel in no ellipsoid
    # (or in a tentative track, which has no pose) has 0 votes for its label
    voxel_labels.min_vote_margin: 1
    # std of an observed ellipsoid centre, metres (0.005)
    model.position_std: 0.005
    # std of an observed ellipsoid orientation, radians (0.03)
    model.rotation_std: 0.03
    # white-noise acceleration density of the constant-velocity model, m/s^1.5 (2.0)
    model.acceleration_noise: 2.0
    # random-walk density of the orientation, rad/s^0.5 (1.0)
    model.rotation_noise: 1.0
    # std of a new part's velocity, m/s (0.5)
    model.initial_velocity_std: 0.5
    # position difference costing 1 in the association, metres, added in quadrature to the
    # predicted position std (0.05)
    model.association_position_scale: 0.05
    # difference of log semi-axes (sorted) costing 1 (0.3)
    model.association_shape_scale: 0.3
    # fraction of a predicted sub-volume's semi-axis added in quadrature to the position scale
    # along that axis (0.0: isotropic). Where the cut between two parts moves, an ellipsoid's
    # centre slides along its long axis, not across it; this makes that slide cheaper than a move
    # sideways (0.0: off by default; with the axis term, 0.3 and 0.6 moved the identity switches by
    # -10 % to +10 % from scene to scene, no gain overall)
    model.association_extent_scale: 0.0
    # cost of an observed long axis perpendicular to the predicted one, scaled by how elongated the
    # rounder of the two is (1 - second / first semi-axis), so near-spherical pieces, whose long
    # axis is arbitrary, pay nothing (20.0; 0: orientation not used; 5 to 20 lowered the switches
    # on the three human scenes, 20 most)
    model.association_axis_weight: 20.0
    # largest association cost of an accepted match (25.0)
    model.gate_cost: 25.0
    # relative length difference under which two axes may come in either order (0.1)
    model.axis_swap_tolerance: 0.1
    # frames a part may go unobserved before its track is removed (5)
    model.max_missing: 5
    # frames in which a new track must be matched before it is confirmed, i.e. published as a part
    # and in the structure (3); until then it is tentative and only takes part in the association.
    # A sliver or phantom that the decomposition cuts off for a frame or two then never shows up in
    # the model
    model.confirm_part_frames: 3
    # a confirmed part unseen for more than this many consecutive frames is left out of the
    # published model (2); its track stays internal, for the association to pick it up again, until
    # ``max_missing``
    model.published_missing: 2
    # a confirmed part unseen this frame is also left out of the published model while a confirmed
    # part seen this frame occupies its last seen place: a sub-volume centre of either within this
    # multiple of a sub-volume of the other (1.0; 0: off). Such a part is mostly the same piece
    # under a second id (its track lost the piece and another took it over). The association is
    # unchanged
    model.replaced_region_scale: 1.0
    # publish a part unseen this frame at its pose of the last frame it was seen (after that
    # frame's refinement), not at its prediction (true). The track itself still predicts with its
    # velocity, for the association. Why: a velocity estimated from a frame or two of jumping
    # ellipsoid centres (a part picked up again after frames unseen, or a fragment taking its
    # place) reaches several m/s, and the prediction carries the published part tens of
    # centimetres off the body within ``published_missing`` frames; holding the pose keeps the
    # association (switches, ARI) as it was. The published covariance and velocity stay the
    # track's
    model.hold_unseen_pose: true
    # association cost added to matching an ellipsoid to a tentative track (1.0), so that of two
    # tracks on one part the confirmed one continues; a cost, not a separate pass, so a tentative
    # track still wins a clearly better match
    model.tentative_cost: 1.0
    # smallest weight of a new observation in the running mean of the semi-axes (0.1; the first
    # 1/0.1 observations are averaged equally)
    model.shape_smoothing: 0.1
    # std of the joint-coincidence potential, metres (0.01)
    model.joint_std: 0.01
    # std added in quadrature to the learned relative-rotation covariance, radians (0.05)
    model.relative_rotation_floor: 0.05
    # smallest weight of a new frame in the relative-pose statistics (0.05)
    model.relative_smoothing: 0.05
    # per-frame decay of the joint-centre least-squares sums (0.98)
    model.joint_forgetting: 0.98
    # weight of the observed joint positions against the fixed-point residuals in the joint-centre
    # least squares, per frame of contact (0.3). Not only for the directions the motion leaves
    # undetermined: the parts' orientations are noisy (small pieces are near-spherical and their
    # axes flip), so the fixed point alone drifts, while the decomposition's contact points stay
    # near the joint. 0.3 against 0.01 lowered the mean joint-centre error from frame 10 on by 0.3
    # to 0.4 voxels on each human scene (0.0 to 0.3 on a second seed; 0.1 to 1 all lowered it) at
    # a cost of 0.03 to 0.09 edge recall, which a lower `confirm_frames` wins back
    model.joint_prior_weight: 0.3
    # accumulate the joint-centre least squares only over the frames in which the two parts were
    # seen in contact (False: over every frame in which both were observed). The rotation centre
    # stays fixed in both parts whether or not the decomposition sees them touch, so every frame is
    # evidence; on the synthetic scenes contact-only frames gave no consistent gain (mean joint
    # error from frame 10 on: dancer 2.15 against 2.26 voxels, protocol 2.19 against 2.08, dog_man
    # 2.39 / 2.38)
    model.joint_contact_only: false
    # joint residual (distance between the joint point seen from the two parts) under which a
    # frame supports a connection, metres (0.03)
    model.residual_threshold: 0.03
    # P(residual below threshold | connection real) (0.8)
    model.hit_rate: 0.8
    # P(residual below threshold | connection not real) (0.5)
    model.false_hit_rate: 0.5
    # probability of a new connection (0.5)
    model.initial_probability: 0.5
    # probabilities are kept in [clip, 1 - clip] so evidence can always change them (0.02)
    model.probability_clip: 0.02
    # a connection whose probability falls below this is dropped (0.05)
    model.drop_probability: 0.05
    # frames with an observed contact before a connection is confirmed, i.e. published and used by
    # BP (1: from its first contact); a connection the joint residuals contradict is dropped by its
    # probability instead, and the spanning forest over support keeps a one-frame contact only
    # where nothing better supported joins the two parts. 1 against 3, means from frame 10 on:
    # edge recall +0.08 to +0.19 on each human scene, precision -0.02 to 0, tree-edit distance
    # lower on every scene and both grids
    model.confirm_frames: 1
    # a connection whose parts were not seen in contact for this many frames is dropped (3; with
    # 10 the mean tree-edit distance from frame 10 on was 0.3-1.5 higher on each human scene and
    # both grids, and edge precision and recall a little lower)
    model.contact_window: 3
    # an ellipsoid (not a fragment) left over by the assignment whose centre lies within this
    # multiple of a part's sub-volume (refined pose) takes that part's id instead of starting a new
    # part (0.0: never). Off by default: absorbing is a relabelling on one frame's evidence, and on
    # a decomposition with about one ellipsoid per true part a left-over ellipsoid inside a part's
    # region is mostly a neighbouring true part (a shank inside a thigh grown by an under-segmented
    # frame), so absorbing it joins two parts and lowers the model's ARI below the per-frame one
    model.absorb_region_scale: 0.0
    # two parts overlap when a sub-volume centre of one lies within this multiple of a sub-volume
    # of the other (1.0; 0 disables the overlap merge)
    model.overlap_scale: 1.0
    # consecutive frames of overlap after which two parts are merged: two tracks that keep
    # occupying the same volume are one rigid part (10, a third of a second at 30 Hz; with 3,
    # neighbouring true parts that overlapped for a few frames of under-segmentation were merged)
    model.overlap_frames: 10
    # an ellipsoid of fewer occupied voxels is a fragment (40, about 1.2 litres at 3.1 cm voxels;
    # 0: none): it is matched to a part only after the larger ellipsoids (second pass, parts not
    # yet seen this frame), is never composed into a part, and is absorbed within
    # ``fragment_region_scale``. Phantom volumes (visual-hull ghosts) and slivers cut off limbs are
    # that small, but on a tight grid so are hands, feet and heads, so a fragment is not assumed to
    # belong to a larger part
    model.fragment_voxels: 40
    # ``absorb_region_scale`` for fragments (0.5: only a fragment whose centre lies deep inside a
    # part's sub-volume takes its id; 0.0: never)
    model.fragment_region_scale: 0.5
    # frames of constant relative pose (and contact), while the pair moves, before two parts
    # merge (15)
    model.merge_window: 15
    # largest deviation of the relative translation from its window mean for a merge, metres
    # (0.01)
    model.merge_translation_tolerance: 0.01
    # largest deviation of the relative rotation from its window mean for a merge, radians (0.05)
    model.merge_rotation_tolerance: 0.05
    # a merge also needs the pair to have moved over the window: one of the two centres this far
    # from its window mean, metres (0.03; 0 leaves translation out), or the orientation as far as
    # merge_min_rotation; parts at rest keep a constant relative pose whatever joins them
    model.merge_min_translation: 0.03
    # the orientation's largest angle from its window mean that counts as motion for a merge,
    # radians (0.15; 0 leaves rotation out; both 0: a constant relative pose alone merges)
    model.merge_min_rotation: 0.15
    # composition takes the ellipsoids whose centres lie within this multiple of a one-ellipsoid
    # part's ellipsoid as that part's sub-volumes (0.0: no composition). Off by default: a part
    # matched to an under-segmented ellipsoid (two true parts in one) would compose the two true
    # parts when they separate again and keep them one part until criterion D splits them; 1.0
    # composes (Kakadiaris & Metaxas' parametric composition) for decompositions that do not
    # under-segment
    model.compose_region_scale: 0.0
    # relative translation change of two sub-volumes that counts as relative motion (criterion D),
    # metres (0.02)
    model.split_translation_tolerance: 0.02
    # relative rotation change of two sub-volumes that counts as relative motion (criteria C/D),
    # radians (0.15)
    model.split_rotation_tolerance: 0.15
    # consecutive frames of relative motion before a split (3)
    model.split_frames: 3
    # refine the poses by belief propagation (True)
    model.enable_bp: true
    # message-passing sweeps per frame (3)
    model.bp_iterations: 3
    # connections below this probability are left out of BP (0.5)
    model.bp_min_probability: 0.5
    # connections observed fewer frames are left out of BP (5)
    model.bp_min_observations: 5
