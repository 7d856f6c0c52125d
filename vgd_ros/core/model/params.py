"""Parameters of the Loose-Limbed model (:mod:`vgd_ros.core.model.loose_limbed`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LooseLimbedParams"]


@dataclass(frozen=True)
class LooseLimbedParams:
    """Every parameter of the Loose-Limbed model, with its unit.

    Attributes:
        em_iterations: most E/M rounds per frame: voxels to the most likely predicted part, then
            each part's pose refitted to its voxels; the rounds stop once no voxel changes part
            (5; 3 lost track at 10 frames/s: model ARI 0.53 against 0.67 per frame on a
            10 frames/s dancer).
        outlier_radius: normalized ellipsoid distance (1: on the surface) beyond which a voxel
            is explained by no part and left to the detector (1.6).
        lost_share: share of the voxels its ellipsoid holds under which a part has lost its
            data in the first E/M round, the one against the prediction (0.25): a limb that
            moved or turned off its prediction. Such a part then claims the unexplained voxels
            out to ``predicted_outlier_radius`` instead of leaving them to the detector (a new
            part, a new id). Over 11 captures voxel id switches 348 → 295, model ARI 0.669 →
            0.662 (docs/quality.md); 0.5: 319 switches, ARI 0.659.
        predicted_outlier_radius: how far a lost part claims unexplained voxels, as a normalized
            ellipsoid distance (3.2, twice ``outlier_radius``).
        min_semi_axis_voxels: smallest semi-axis a part uses to claim voxels, in voxels, so that
            a thin part still reaches the voxels along its sides (1.0).
        observable_gap: relative difference of two axes' spread from which a rotation about the
            third axis is fully taken from the voxels; below it, only in proportion (about the
            long axis of a round limb the rotation is not observable and stays predicted) (0.3).
        shape_rate: weight of a frame's fitted semi-axes in a confirmed part's shape (0.2): the
            shape adapts slowly, so a cut misplaced for a frame does not reshape the part.
        rotation_rate: share of the turn towards the voxels' principal axes taken in each E/M
            round (1.0: all of it; 0.5 damped the fits' jitter at 30 frames/s but lagged behind
            limbs at 10 frames/s).
        velocity_rate: weight of a frame's measured velocity in the velocity that predicts the
            next frame's centres (0.5).
        joint_weight: pull of a connected pair's joint points towards each other in the centre
            fit, in voxels: a part with this many voxels weighs as much as one joint (20.0; 0:
            the parts are fitted independently).
        min_fit_voxels: voxels a part needs in a frame to be fitted (seen); with fewer it keeps
            its prediction (and its joints) (5).
        new_part_voxels: unexplained voxels of one of the frame's ellipsoids that start a new
            part (15, the decomposition's min_voxels).
        new_part_share: share of an ellipsoid's voxels that must be unexplained for them to start
            a new part (0.5): matter the model covers is refitted, not detected again.
        reacquire_distance: a confirmed part that has lost its data (``lost_share``) takes over
            the unexplained voxels of one of the frame's ellipsoids whose centre lies within this
            many of its longest semi-axes of its predicted centre, instead of them starting a
            new part (and a new id): the decomposition re-initializes the part (2.5; 0: off).
            A forearm swung sideways between two frames (protocol) lost its id this way. On 14
            captures voxel switches 292 → 259 at the same model ARI (0.7305 → 0.7304; protocol
            22 → 16, noise 8 dancer 18 → 9); 1.0: 291, 4.0: 261; 4 held-out captures 64 → 63.
        reinit_unexplained: share of the frame's voxels left unexplained at which the model has
            lost its data and restarts from the frame's decomposition (new ids) (0.6).
        confirm_frames: frames in which a new part must be seen before it is confirmed (3); until
            then it is published with ``tentative`` set, and leaves the model at its first frame
            unseen. A connection needs as many frames of contact to be published.
        max_missing: consecutive frames a confirmed part may go unseen before it is removed (5).
        published_missing: a part unseen for more consecutive frames than this is left out of the
            published model (2) while its track waits for its data.
        vote_window: recent frames over which the decomposition's cuts are counted for splits
            and merges (10).
        split_frames: frames of the window in which the decomposition cut a confirmed part into
            two pieces or more before it is split where the frame cuts it (9): a cut that the
            per-frame decomposition keeps making is where the part bends. With the
            decomposition's cuts at narrowings, on 14 captures (bench scenes, standing, hard and
            odd-rate ones) 6 / 7 / 8 / 9 / 10 gave mean model ARI 0.681 / 0.707 / 0.717 / 0.731
            / 0.729 and voxel switches 364 / 361 / 304 / 294 / 286; 9 lost on two (standing
            0.628 -> 0.567, a 36-frame protocol 0.749 -> 0.729) and gained up to 0.25 (the
            20 frames/s dancer 0.549 -> 0.802, the hard dancer 0.637 -> 0.875).
        split_piece_share: share of the part's voxels an ellipsoid of the frame must hold to be a
            piece of it (0.15; 0.3 and 0.2 left parts that the first frame under-segmented whole:
            protocol model ARI 0.68 and 0.70 against 0.78).
        split_piece_voxels: voxels each piece must hold, at least (30): the decomposition keeps
            cutting some small parts (a foot, an upper arm of 45 voxels) where they do not bend,
            and a split pair is never merged again.
        split_cut_spread: largest spread (max - min) of the cut's place along the part's long
            axis over the cutting frames for a split, in voxels (3.0): a joint stays where it is
            in the part, while the decomposition's cuts through one long part wander (the
            protocol's upper arms were split in two by a cut that moved 6-10 voxels as a forearm
            left them). On 14 captures model ARI 0.7304 → 0.7327, voxel switches 259 → 262
            (dog_man 0.778 → 0.794); on the 150-frame protocol switches 17 → 13, ARI 0.829 →
            0.816; on 4 held-out captures 63 → 56 and 0.798 → 0.806. 2: 249 switches and 0.736
            on the 14, the protocol 0.798; 4 and 6: as without.
        merge_frames: frames of the window in which one ellipsoid of the frame held most of two
            touching parts before they are merged (6).
        merge_share: share of each part's voxels that ellipsoid must hold (0.5).
        merge_translation_voxels: largest change of the two parts' distance over the window for
            a merge, in voxels (3.0): they move as one body.
        merge_fill: share of the ellipsoid of their moments that the union of two parts' voxels
            must fill to be merged (1: a solid ellipsoid, ~0.9 a cylinder, low for a bent or
            branching set) (0.65).
        contact_window: frames without contact after which a connection is dropped (3).
        joint_forgetting: factor by which a connection's earlier frames weigh less each frame
            in the least-squares joint centre (0.95).
        joint_prior_weight: pull of the joint centre towards the frame's contact point in the
            least squares, against one frame's rigid constraint (0.1): the point fixed in both
            parts is ill-defined while they do not rotate relative to each other.
        max_gap_s: a gap between frames above this many seconds (or time going backwards) is
            not bridged by the velocities: the parts are predicted where they were (1.0).
    """

    em_iterations: int = 5
    outlier_radius: float = 1.6
    lost_share: float = 0.25
    predicted_outlier_radius: float = 3.2
    min_semi_axis_voxels: float = 1.0
    observable_gap: float = 0.3
    shape_rate: float = 0.2
    rotation_rate: float = 1.0
    velocity_rate: float = 0.5
    joint_weight: float = 20.0
    min_fit_voxels: int = 5
    new_part_voxels: int = 15
    new_part_share: float = 0.5
    reacquire_distance: float = 2.5
    reinit_unexplained: float = 0.6
    confirm_frames: int = 3
    max_missing: int = 5
    published_missing: int = 2
    vote_window: int = 10
    split_frames: int = 9
    split_piece_share: float = 0.15
    split_piece_voxels: int = 30
    split_cut_spread: float = 3.0
    merge_frames: int = 6
    merge_share: float = 0.5
    merge_translation_voxels: float = 3.0
    merge_fill: float = 0.65
    contact_window: int = 3
    joint_forgetting: float = 0.95
    joint_prior_weight: float = 0.1
    max_gap_s: float = 1.0

    def __post_init__(self) -> None:
        counts = {
            "em_iterations": 1,
            "min_fit_voxels": 1,
            "new_part_voxels": 1,
            "split_piece_voxels": 1,
            "confirm_frames": 1,
            "max_missing": 0,
            "published_missing": 0,
            "vote_window": 1,
            "split_frames": 1,
            "merge_frames": 1,
            "contact_window": 1,
        }
        for name, low in counts.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        positive = (
            "outlier_radius",
            "predicted_outlier_radius",
            "min_semi_axis_voxels",
            "observable_gap",
            "merge_translation_voxels",
            "split_cut_spread",
            "joint_prior_weight",
            "max_gap_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in ("joint_weight", "reacquire_distance"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        unit = ("shape_rate", "rotation_rate", "velocity_rate", "joint_forgetting")
        for name in unit:
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        shares = (
            "lost_share",
            "new_part_share",
            "reinit_unexplained",
            "merge_share",
            "split_piece_share",
            "merge_fill",
        )
        for name in shares:
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
