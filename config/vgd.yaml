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
    drop_warning_fraction: 0.2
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
    # largest stamp spread accepted within a set, seconds; 0 = half the cameras' frame period,
    # estimated from their stamps (with silent_timeout_s 0: no limit)
    ingest.max_interval_s: 0.0
    # the synchronizer's wait (stamp time): a camera whose stamps lag the newest by more than this is
    # left out of the sets until it speaks again; 0 = always wait for all cameras, no partial sets
    ingest.silent_timeout_s: 1.0
    # fewest cameras of a set (an instant lacking some images gives a set of those present): below 1
    # a fraction of the served cameras, rounded up (0.75: 3 of 4, 6 of 8); from 1 a number
    ingest.min_cameras: 0.75
    # background regions enclosed by a camera's foreground and smaller than this share of its
    # image are filled (a hole in one view carves a tunnel through the volume); 0 = off
    ingest.max_hole_fraction: 0.0004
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
    # raise the floor to each frame's noise that the learned variance does not explain (robust
    # lower-quartile estimate; one background frame learns no variance) (gaussian)
    ingest.background.frame_noise: true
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
    # consecutive rejected ellipsoids (step d) after which the rest of the current component is
    # marked analyzed (100). Paper silent: its loop searches the component again after every
    # rejection, quadratic on a large sparse component of noise (a random 20 % fill: 26 s at 48³);
    # the synthetic scenes never reject more than 23 in a row, so their decompositions are unchanged
    decomposition.max_rejections: 100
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
    # after move_cuts, take off each ellipsoid the pieces its voxels fall apart into across its
    # long axis (all but the one on the axis) and give them to the ellipsoid they touch most
    decomposition.split_branches: true
    # voxels a piece of a one-voxel slice needs to count as a branch in split_branches
    decomposition.branch_min_voxels: 3
    # share of its slice's largest piece a piece must hold to count as a branch (0: any piece)
    decomposition.branch_min_share: 0.0
    # a branch goes back where the receiving ellipsoid, refitted, encloses less of it than this
    decomposition.branch_enclosed_share: 0.5
    # a branch that no neighbour takes becomes an ellipsoid of its own (where it can)
    decomposition.branch_new_ellipsoids: false
    # after split_branches, cut an ellipsoid in two at the narrowest slice across its long axis
    # (a waist, a hip) where both halves stay valid and cover as much
    decomposition.split_narrowings: true
    # how much narrower than the slices on each side (fraction) the cut slice must be
    decomposition.narrowing_depth: 0.1
    # quantile of each side's slices the cut slice is compared with (1 = the widest)
    decomposition.narrowing_side_quantile: 0.75
    # voxels each half of a split_narrowings cut must hold (and min_voxels at least)
    decomposition.narrowing_min_voxels: 20
    # merge an ellipsoid of fewer voxels into the touching one whose union stays within
    # max_empty_ratio and encloses it (least empty union first); 0 = off
    decomposition.absorb_voxels: 30

/**/loose_limbed_model:
  ros__parameters:
    # an ellipsoid array waits this long (stamp time) for the labelled voxels of its frame (the model
    # explains the voxels, so a frame needs both).
    pair_timeout_s: 1.0
    # publish ``part_voxels``, the model's part of every occupied voxel.
    part_voxels: true
    # most E/M rounds per frame: voxels to the most likely predicted part, then each part's pose
    # refitted to its voxels; the rounds stop once no voxel changes part (5; 3 lost track at 10
    # frames/s: model ARI 0.53 against 0.67 per frame on a 10 frames/s dancer).
    model.em_iterations: 5
    # normalized ellipsoid distance (1: on the surface) beyond which a voxel is explained by no part
    # and left to the detector (1.6).
    model.outlier_radius: 1.6
    # share of the voxels its ellipsoid holds under which a part has lost its data in the first E/M
    # round, the one against the prediction (0.25): a limb that moved or turned off its prediction.
    # Such a part then claims the unexplained voxels out to ``predicted_outlier_radius`` instead of
    # leaving them to the detector (a new part, a new id). Over 11 captures voxel id switches 348 →
    # 295, model ARI 0.669 → 0.662 (docs/quality.md); 0.5: 319 switches, ARI 0.659.
    model.lost_share: 0.25
    # how far a lost part claims unexplained voxels, as a normalized ellipsoid distance (3.2, twice
    # ``outlier_radius``).
    model.predicted_outlier_radius: 3.2
    # smallest semi-axis a part uses to claim voxels, in voxels, so that a thin part still reaches
    # the voxels along its sides (1.0).
    model.min_semi_axis_voxels: 1.0
    # relative difference of two axes' spread from which a rotation about the third axis is fully
    # taken from the voxels; below it, only in proportion (about the long axis of a round limb the
    # rotation is not observable and stays predicted) (0.3).
    model.observable_gap: 0.3
    # weight of a frame's fitted semi-axes in a confirmed part's shape (0.2): the shape adapts
    # slowly, so a cut misplaced for a frame does not reshape the part.
    model.shape_rate: 0.2
    # share of the turn towards the voxels' principal axes taken in each E/M round (1.0: all of it;
    # 0.5 damped the fits' jitter at 30 frames/s but lagged behind limbs at 10 frames/s).
    model.rotation_rate: 1.0
    # weight of a frame's measured velocity in the velocity that predicts the next frame's centres
    # (0.5).
    model.velocity_rate: 0.5
    # pull of a connected pair's joint points towards each other in the centre fit, in voxels: a part
    # with this many voxels weighs as much as one joint (20.0; 0: the parts are fitted
    # independently).
    model.joint_weight: 20.0
    # voxels a part needs in a frame to be fitted (seen); with fewer it keeps its prediction (and its
    # joints) (5).
    model.min_fit_voxels: 5
    # unexplained voxels of one of the frame's ellipsoids that start a new part (15, the
    # decomposition's min_voxels).
    model.new_part_voxels: 15
    # share of an ellipsoid's voxels that must be unexplained for them to start a new part (0.5):
    # matter the model covers is refitted, not detected again.
    model.new_part_share: 0.5
    # a confirmed part that has lost its data (``lost_share``) takes over the unexplained voxels of
    # one of the frame's ellipsoids whose centre lies within this many of its longest semi-axes of
    # its predicted centre, instead of them starting a new part (and a new id): the decomposition re-
    # initializes the part (2.5; 0: off). A forearm swung sideways between two frames (protocol) lost
    # its id this way. On 14 captures voxel switches 292 → 259 at the same model ARI (0.7305 →
    # 0.7304; protocol 22 → 16, noise 8 dancer 18 → 9); 1.0: 291, 4.0: 261; 4 held-out captures 64 →
    # 63.
    model.reacquire_distance: 2.5
    # share of the frame's voxels left unexplained at which the model has lost its data and restarts
    # from the frame's decomposition (new ids) (0.6).
    model.reinit_unexplained: 0.6
    # frames in which a new part must be seen before it is confirmed (3); until then it is published
    # with ``tentative`` set, and leaves the model at its first frame unseen. A connection needs as
    # many frames of contact to be published.
    model.confirm_frames: 3
    # consecutive frames a confirmed part may go unseen before it is removed (5).
    model.max_missing: 5
    # a part unseen for more consecutive frames than this is left out of the published model (2)
    # while its track waits for its data.
    model.published_missing: 2
    # recent frames over which the decomposition's cuts are counted for splits and merges (10).
    model.vote_window: 10
    # frames of the window in which the decomposition cut a confirmed part into two pieces or more
    # before it is split where the frame cuts it (9): a cut that the per-frame decomposition keeps
    # making is where the part bends. With the decomposition's cuts at narrowings, on 14 captures
    # (bench scenes, standing, hard and odd-rate ones) 6 / 7 / 8 / 9 / 10 gave mean model ARI 0.681 /
    # 0.707 / 0.717 / 0.731 / 0.729 and voxel switches 364 / 361 / 304 / 294 / 286; 9 lost on two
    # (standing 0.628 -> 0.567, a 36-frame protocol 0.749 -> 0.729) and gained up to 0.25 (the 20
    # frames/s dancer 0.549 -> 0.802, the hard dancer 0.637 -> 0.875).
    model.split_frames: 9
    # share of the part's voxels an ellipsoid of the frame must hold to be a piece of it (0.15; 0.3
    # and 0.2 left parts that the first frame under-segmented whole: protocol model ARI 0.68 and 0.70
    # against 0.78).
    model.split_piece_share: 0.15
    # voxels each piece must hold, at least (30): the decomposition keeps cutting some small parts (a
    # foot, an upper arm of 45 voxels) where they do not bend, and a split pair is never merged
    # again.
    model.split_piece_voxels: 30
    # largest spread (max - min) of the cut's place along the part's long axis over the cutting
    # frames for a split, in voxels (3.0): a joint stays where it is in the part, while the
    # decomposition's cuts through one long part wander (the protocol's upper arms were split in two
    # by a cut that moved 6-10 voxels as a forearm left them). On 14 captures model ARI 0.7304 →
    # 0.7327, voxel switches 259 → 262 (dog_man 0.778 → 0.794); on the 150-frame protocol switches 17
    # → 13, ARI 0.829 → 0.816; on 4 held-out captures 63 → 56 and 0.798 → 0.806. 2: 249 switches and
    # 0.736 on the 14, the protocol 0.798; 4 and 6: as without.
    model.split_cut_spread: 3.0
    # frames of the window in which one ellipsoid of the frame held most of two touching parts before
    # they are merged (6).
    model.merge_frames: 6
    # share of each part's voxels that ellipsoid must hold (0.5).
    model.merge_share: 0.5
    # largest change of the two parts' distance over the window for a merge, in voxels (3.0): they
    # move as one body.
    model.merge_translation_voxels: 3.0
    # share of the ellipsoid of their moments that the union of two parts' voxels must fill to be
    # merged (1: a solid ellipsoid, ~0.9 a cylinder, low for a bent or branching set) (0.65).
    model.merge_fill: 0.65
    # frames without contact after which a connection is dropped (3).
    model.contact_window: 3
    # factor by which a connection's earlier frames weigh less each frame in the least-squares joint
    # centre (0.95).
    model.joint_forgetting: 0.95
    # pull of the joint centre towards the frame's contact point in the least squares, against one
    # frame's rigid constraint (0.1): the point fixed in both parts is ill-defined while they do not
    # rotate relative to each other.
    model.joint_prior_weight: 0.1
    # a gap between frames above this many seconds (or time going backwards) is not bridged by the
    # velocities: the parts are predicted where they were (1.0).
    model.max_gap_s: 1.0
