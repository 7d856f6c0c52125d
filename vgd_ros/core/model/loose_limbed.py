"""The Loose-Limbed model of an observed object, refined over frames (DESIGN §4.3).

Each frame's Volume Geometric Decomposition gives ellipsoids (candidate rigid parts) and joints
(ellipsoids whose voxels touch). :class:`LooseLimbedModel` turns that stream into a graph whose
nodes are *parts* and whose edges are *connections*:

* a part has a shape (semi-axes smoothed over its observations) and a Gaussian belief over its
  pose (position, orientation; 6×6 covariance over x, y, z and the rotation vector about the
  world x, y, z, see :mod:`vgd_ros.core.model.geometry`) with a velocity;
* a connection has the pairwise potential of Sigal et al. (2003): the joint point, fixed in each
  part's body frame, must coincide in the world (Gaussian, ``joint_std``), and the relative
  orientation follows a Gaussian learned over frames (mean relative rotation and covariance of
  the rotation-vector deviation from it).

One :meth:`LooseLimbedModel.update` per frame runs, in order:

1. **Prediction** of every part with a constant-velocity model.
2. **Association** of the ellipsoids with the parts' sub-volumes (Hungarian assignment on a
   predicted-position + shape cost with a gate); ellipsoid axes are resolved against the
   predicted orientation (sign flips and swaps of nearly equal axes, right-handed). Small
   ellipsoids (fragments, ``fragment_voxels``) are matched in a second pass, to the parts the
   first one left unseen, so they never take a part's place from a larger ellipsoid.
3. **Composition** (the 3D analogue of Kakadiaris & Metaxas' parametric composition, off by
   default, ``compose_region_scale``): a part seen as one ellipsoid whose region now holds two
   becomes a part with two sub-volumes.
4. **Kalman update** of each part's pose from its matched sub-volumes; a left-over fragment whose
   centre lies deep inside a part's sub-volume takes that part's id (``fragment_region_scale``;
   larger left-over ellipsoids only with ``absorb_region_scale``, off by default); the other
   left-over ellipsoids start new parts; parts unseen for ``max_missing`` frames are removed.
   Two ellipsoids of one frame share a part id only on such geometric evidence or after a merge
   (step 7, evidence over frames): each relabelling joins their voxels, so a wrong one lowers
   the model's ARI below the per-frame decomposition's.
5. **Connections**: created from the decomposition's joints; each joint centre is the point
   fixed in both parts' frames, by linear least squares over frames (Kakadiaris & Metaxas §4:
   joints as rotation centres); the connection's probability is a Bayes filter on whether that
   point keeps coinciding; its support counts the frames in which the contact was seen.
6. **Belief propagation** over the published tree refines the poses (Gaussian BP, see below).
7. **Structure**: split a composed part whose sub-volumes move relative to each other (criteria
   C and D), drop connections whose probability fell below ``drop_probability`` or whose parts
   were not seen in contact for ``contact_window`` frames, merge touching parts whose relative
   pose stays constant over ``merge_window`` frames and parts whose volumes keep overlapping
   for ``overlap_frames`` frames.
8. **Published structure**: the connections seen in at least ``confirm_frames`` frames, reduced
   to the maximum spanning forest over their support (one tree per connected group, see
   :meth:`LooseLimbedModel._tree`); the other candidates keep gathering evidence.

Why Gaussian BP and not particles (NBP / PAMPAS): the decomposition gives one ellipsoid per
part per frame, so each part's evidence is unimodal and the Kalman posterior is Gaussian; the
joint-coincidence constraint linearized about the current poses is linear-Gaussian, so Gaussian
messages are exact for it (on a tree, after as many sweeps as its diameter) and cost a few 6×6
solves per edge. Non-parametric BP (Sudderth et al. 2003) and PAMPAS (Isard 2003) represent
messages by particles / kernel mixtures, which is what multimodal evidence (several candidate
ellipsoids per part, occlusions, image likelihoods) needs, at hundreds of times the cost. The
message-passing structure is kept separate (:func:`~vgd_ros.core.model.geometry.gaussian_bp`
takes node potentials and pairwise factors), so a particle version can replace it.

The joint least squares and the relative-pose statistics use the Kalman (pre-BP) poses, so the
evidence about a connection never contains that connection's own prior.

References:
    Sigal, L., Isard, M., Sigelman, B. H., Black, M. J. (2003). Attractive people: Assembling
    loose-limbed models using non-parametric belief propagation. NIPS 2003, pp. 1539–1546.
    Isard, M. (2003). PAMPAS: Real-valued graphical models for computer vision. CVPR 2003,
    pp. 613–620.
    Sudderth, E. B., Ihler, A. T., Freeman, W. T., Willsky, A. S. (2003). Nonparametric Belief
    Propagation. CVPR 2003.
    Kakadiaris, I. A., Metaxas, D. (1998). Three-dimensional human body model acquisition from
    multiple views. IJCV 30(3), pp. 191–218 (part decomposition criteria C and D, §3.3–3.5;
    rotation centres, §4).
    Chow, C. K., Liu, C. N. (1968). Approximating discrete probability distributions with
    dependence trees. IEEE Trans. Information Theory 14(3), pp. 462–467 (maximum spanning tree
    of pairwise evidence).
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §7 (refinement by NBP / PAMPAS
    left as future work).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from vgd_ros.core.model.geometry import (
    chordal_mean,
    combined_shape,
    exp_so3,
    gaussian_bp,
    log_so3,
    log_so3_batch,
    resolve_axes,
    skew,
)
from vgd_ros.core.types import Ellipsoid, Joint

__all__ = [
    "ConnectionState",
    "LooseLimbedModel",
    "LooseLimbedParams",
    "ModelState",
    "PartState",
]

# Cost given to gated-out pairs so the Hungarian solver never prefers them (finite, because
# linear_sum_assignment rejects a matrix with an infeasible row).
_FORBIDDEN = 1e9


@dataclass(frozen=True)
class LooseLimbedParams:
    """Every parameter of :class:`LooseLimbedModel`, with its unit.

    Attributes:
        position_std: std of an observed ellipsoid centre, metres (0.005).
        rotation_std: std of an observed ellipsoid orientation, radians (0.03).
        acceleration_noise: white-noise acceleration density of the constant-velocity model,
            m/s^1.5 (2.0).
        rotation_noise: random-walk density of the orientation, rad/s^0.5 (1.0).
        initial_velocity_std: std of a new part's velocity, m/s (0.5).
        association_position_scale: position difference costing 1 in the association, metres,
            added in quadrature to the predicted position std (0.05).
        association_shape_scale: difference of log semi-axes (sorted) costing 1 (0.3).
        association_extent_scale: fraction of a predicted sub-volume's semi-axis added in
            quadrature to the position scale along that axis (0.0: isotropic). Where the cut
            between two parts moves, an ellipsoid's centre slides along its long axis, not
            across it; this makes that slide cheaper than a move sideways (0.0: off by default;
            with the axis term, 0.3 and 0.6 moved the identity switches by -10 % to +10 % from
            scene to scene, no gain overall).
        association_axis_weight: cost of an observed long axis perpendicular to the predicted
            one, scaled by how elongated the rounder of the two is (1 - second / first
            semi-axis), so near-spherical pieces, whose long axis is arbitrary, pay nothing
            (20.0; 0: orientation not used; 5 to 20 lowered the switches on the three human
            scenes, 20 most).
        gate_cost: largest association cost of an accepted match (25.0).
        axis_swap_tolerance: relative length difference under which two axes may come in
            either order (0.1).
        max_missing: frames a part may go unobserved before its track is removed (5).
        confirm_part_frames: frames in which a new track must be matched before it is
            confirmed, i.e. published as a part and in the structure (3); until then it is
            tentative and only takes part in the association. A sliver or phantom that the
            decomposition cuts off for a frame or two then never shows up in the model.
        published_missing: a confirmed part unseen for more than this many consecutive frames
            is left out of the published model (2); its track stays internal, for the
            association to pick it up again, until ``max_missing``.
        replaced_region_scale: a confirmed part unseen this frame is also left out of the
            published model while a confirmed part seen this frame occupies its last seen
            place: a sub-volume centre of either within this multiple of a sub-volume of the
            other (1.0; 0: off). Such a part is mostly the same piece under a second id (its
            track lost the piece and another took it over), published next to it. The
            association is unchanged; means over frames 10 on (``vgd eval``), dancer /
            protocol / dog_man: tree-edit distance 16.4 / 20.4 / 45.7 → 13.7 / 18.6 / 41.0,
            edge precision 0.61 / 0.48 / 0.43 → 0.66 / 0.53 / 0.49, edge recall 0.64 / 0.51 /
            0.35 → 0.59 / 0.44 / 0.33 (0.5: half the gain; 1.5: as 1.0 with less recall;
            ``published_missing`` 0 instead, publishing no unseen part: 13.5 / 18.6 / 41.3,
            recall 0.55 / 0.42 / 0.29).
        hold_unseen_pose: publish a part unseen this frame at its pose of the last frame it was
            seen (after that frame's refinement), not at its prediction (True). The track itself
            still predicts with its velocity, for the association. Why: a velocity estimated
            from a frame or two of jumping ellipsoid centres (a part picked up again after
            frames unseen, or a fragment taking its place) reaches several m/s, and the
            prediction carries the published part tens of centimetres off the body within
            ``published_missing`` frames; holding the pose keeps the association (switches,
            ARI) as it was. The published covariance and velocity stay the track's.
        tentative_cost: association cost added to matching an ellipsoid to a tentative track
            (1.0), so that of two tracks on one part the confirmed one continues; a cost, not a
            separate pass, so a tentative track still wins a clearly better match.
        shape_smoothing: smallest weight of a new observation in the running mean of the
            semi-axes (0.1; the first 1/0.1 observations are averaged equally).
        joint_std: std of the joint-coincidence potential, metres (0.01).
        relative_rotation_floor: std added in quadrature to the learned relative-rotation
            covariance, radians (0.05).
        relative_smoothing: smallest weight of a new frame in the relative-pose statistics
            (0.05).
        joint_forgetting: per-frame decay of the joint-centre least-squares sums (0.98).
        joint_prior_weight: weight of the observed joint positions against the fixed-point
            residuals in the joint-centre least squares, per frame of contact (0.3). Not only
            for the directions the motion leaves undetermined: the parts' orientations are
            noisy (small pieces are near-spherical and their axes flip), so the fixed point
            alone drifts, while the decomposition's contact points stay near the joint. 0.3
            against 0.01 lowered the mean joint-centre error from frame 10 on by 0.3 to 0.4
            voxels on each human scene (0.0 to 0.3 on a second seed; 0.1 to 1 all lowered it)
            at a cost of 0.03 to 0.09 edge recall, which a lower ``confirm_frames`` wins back.
        joint_contact_only: accumulate the joint-centre least squares only over the frames in
            which the two parts were seen in contact (False: over every frame in which both were
            observed). The rotation centre stays fixed in both parts whether or not the
            decomposition sees them touch, so every frame is evidence; on the synthetic scenes
            contact-only frames gave no consistent gain (mean joint error from frame 10 on:
            dancer 2.15 against 2.26 voxels, protocol 2.19 against 2.08, dog_man 2.39 / 2.38).
        residual_threshold: joint residual (distance between the joint point seen from the two
            parts) under which a frame supports a connection, metres (0.03).
        hit_rate: P(residual below threshold | connection real) (0.8).
        false_hit_rate: P(residual below threshold | connection not real) (0.5).
        initial_probability: probability of a new connection (0.5).
        probability_clip: probabilities are kept in [clip, 1 - clip] so evidence can always
            change them (0.02).
        drop_probability: a connection whose probability falls below this is dropped (0.05).
        confirm_frames: frames with an observed contact before a connection is confirmed, i.e.
            published and used by BP (1: from its first contact); a connection the joint
            residuals contradict is dropped by its probability instead, and the maximum spanning
            forest over support keeps a one-frame contact only where nothing better supported
            joins the two parts. Means from frame 10 on (dancer / protocol / dog_man), 1 against
            3: edge recall 0.77 / 0.52 / 0.42 against 0.58 / 0.44 / 0.33, edge precision
            0.65 / 0.52 / 0.48 against 0.65 / 0.53 / 0.50, tree-edit distance 12.1 / 18.3 / 40.0
            against 13.9 / 18.6 / 41.0; on the 1.6 cm grid likewise (recall +0.06 to +0.12,
            precision −0.02 to 0, tree-edit distance 9.8 / 16.6 / 31.3 against 11.1 / 17.0 /
            32.7); 2 lies between. Earlier, 3 against 5 had raised the recall by 0.09 to 0.18.
        contact_window: a connection whose parts were not seen in contact for this many frames
            is dropped (3). Means from frame 10 on (dancer / protocol / dog_man), 3 against 10:
            tree-edit distance 10.8 / 17.3 / 38.5 against 12.1 / 18.3 / 40.0, edge precision
            0.68 / 0.54 / 0.49 against 0.65 / 0.52 / 0.48, recall 0.80 / 0.54 / 0.43 against
            0.77 / 0.52 / 0.42; on the 1.6 cm grid tree-edit distance 9.2 / 16.2 / 31.0 against
            9.8 / 16.6 / 31.3; 2, 5 and 7 lie about between. The likely reason (not measured): a
            contact that has not been seen for a tenth of a second has mostly ended for good (a
            track moved on, a fragment gone), and a kept connection holds its place in the tree
            against the contact that replaced it.
        absorb_region_scale: an ellipsoid (not a fragment) left over by the assignment whose
            centre lies within this multiple of a part's sub-volume (refined pose) takes that
            part's id instead of starting a new part (0.0: never). Off by default: absorbing
            is a relabelling on one frame's evidence, and on a decomposition with about one
            ellipsoid per true part a left-over ellipsoid inside a part's region is mostly a
            neighbouring true part (a shank inside a thigh grown by an under-segmented frame),
            so absorbing it joins two parts and lowers the model's ARI below the per-frame one.
        overlap_scale: two parts overlap when a sub-volume centre of one lies within this
            multiple of a sub-volume of the other (1.0; 0 disables the overlap merge).
        overlap_frames: consecutive frames of overlap after which two parts are merged: two
            tracks that keep occupying the same volume are one rigid part (10, a third of a
            second at 30 Hz; with 3, neighbouring true parts that overlapped for a few frames of
            under-segmentation were merged).
        fragment_voxels: an ellipsoid of fewer occupied voxels is a fragment (40, about 1.2 litres
            at 3.1 cm voxels; 0: none): it is matched to a part only after the larger ellipsoids
            (second pass, parts not yet seen this frame), is never composed into a part, and
            is absorbed within ``fragment_region_scale``. Phantom volumes (visual-hull ghosts)
            and slivers cut off limbs are that small, but on a tight grid so are hands, feet
            and heads, so a fragment is not assumed to belong to a larger part.
        fragment_region_scale: ``absorb_region_scale`` for fragments (0.5: only a fragment
            whose centre lies deep inside a part's sub-volume takes its id; 0.0: never).
        merge_window: frames of constant relative pose (and contact), while the pair moves,
            before two parts merge (15).
        merge_translation_tolerance: largest deviation of the relative translation from its
            window mean for a merge, metres (0.01).
        merge_rotation_tolerance: largest deviation of the relative rotation from its window
            mean for a merge, radians (0.05).
        merge_min_translation: a merge also needs the pair to have moved over the window: one
            of the two centres at least this far from its window mean (metres, 0.03; steady
            motion travels about twice that over the window), or the orientation as far as
            ``merge_min_rotation``; 0 leaves the translation out of the test. Two parts at rest
            keep a constant relative pose whether or not a joint joins them, so stillness is no
            evidence of rigidity: the protocol scene holds most of the body still for seconds,
            and on a 1.6 cm grid the parts' poses are steady enough that the merge joined still
            neighbours (model ARI 0.675 → 0.658 there). Both 0: a constant relative pose alone
            merges.
        merge_min_rotation: the orientation's largest angle from its window mean that counts as
            motion for a merge, radians (0.15; 0 leaves the rotation out of the test).
        compose_region_scale: composition takes the ellipsoids whose centres lie within this
            multiple of a one-ellipsoid part's ellipsoid as that part's sub-volumes (0.0: no
            composition). Off by default: a part matched to an under-segmented ellipsoid (two
            true parts in one) would compose the two true parts when they separate again and
            keep them one part until criterion D splits them; 1.0 composes (Kakadiaris &
            Metaxas' parametric composition) for decompositions that do not under-segment.
        split_translation_tolerance: relative translation change of two sub-volumes that counts
            as relative motion (criterion D), metres (0.02).
        split_rotation_tolerance: relative rotation change of two sub-volumes that counts as
            relative motion (criteria C/D), radians (0.15).
        split_frames: consecutive frames of relative motion before a split (3).
        enable_bp: refine the poses by belief propagation (True).
        bp_iterations: message-passing sweeps per frame (3).
        bp_min_probability: connections below this probability are left out of BP (0.5).
        bp_min_observations: connections observed fewer frames are left out of BP (5).
    """

    position_std: float = 0.005
    rotation_std: float = 0.03
    acceleration_noise: float = 2.0
    rotation_noise: float = 1.0
    initial_velocity_std: float = 0.5
    association_position_scale: float = 0.05
    association_shape_scale: float = 0.3
    association_extent_scale: float = 0.0
    association_axis_weight: float = 20.0
    gate_cost: float = 25.0
    axis_swap_tolerance: float = 0.1
    max_missing: int = 5
    confirm_part_frames: int = 3
    published_missing: int = 2
    replaced_region_scale: float = 1.0
    hold_unseen_pose: bool = True
    tentative_cost: float = 1.0
    shape_smoothing: float = 0.1
    joint_std: float = 0.01
    relative_rotation_floor: float = 0.05
    relative_smoothing: float = 0.05
    joint_forgetting: float = 0.98
    joint_prior_weight: float = 0.3
    joint_contact_only: bool = False
    residual_threshold: float = 0.03
    hit_rate: float = 0.8
    false_hit_rate: float = 0.5
    initial_probability: float = 0.5
    probability_clip: float = 0.02
    drop_probability: float = 0.05
    confirm_frames: int = 1
    contact_window: int = 3
    absorb_region_scale: float = 0.0
    overlap_scale: float = 1.0
    overlap_frames: int = 10
    fragment_voxels: int = 40
    fragment_region_scale: float = 0.5
    merge_window: int = 15
    merge_translation_tolerance: float = 0.01
    merge_rotation_tolerance: float = 0.05
    merge_min_translation: float = 0.03
    merge_min_rotation: float = 0.15
    compose_region_scale: float = 0.0
    split_translation_tolerance: float = 0.02
    split_rotation_tolerance: float = 0.15
    split_frames: int = 3
    enable_bp: bool = True
    bp_iterations: int = 3
    bp_min_probability: float = 0.5
    bp_min_observations: int = 5

    def __post_init__(self) -> None:
        positive = (
            "position_std",
            "rotation_std",
            "acceleration_noise",
            "rotation_noise",
            "initial_velocity_std",
            "association_position_scale",
            "association_shape_scale",
            "gate_cost",
            "joint_std",
            "relative_rotation_floor",
            "joint_prior_weight",
            "residual_threshold",
            "merge_translation_tolerance",
            "merge_rotation_tolerance",
            "split_translation_tolerance",
            "split_rotation_tolerance",
        )
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        unit_open = ("shape_smoothing", "relative_smoothing", "joint_forgetting")
        for name in unit_open:
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        probabilities = (
            "hit_rate",
            "false_hit_rate",
            "initial_probability",
            "drop_probability",
            "bp_min_probability",
        )
        for name in probabilities:
            value = getattr(self, name)
            if not 0 < value < 1:
                raise ValueError(f"{name} must be in (0, 1), got {value!r}")
        if not 0 < self.probability_clip < 0.5:
            raise ValueError(
                f"probability_clip must be in (0, 0.5), got {self.probability_clip!r}"
            )
        if not 0 <= self.axis_swap_tolerance < 1:
            raise ValueError(
                f"axis_swap_tolerance must be in [0, 1), got {self.axis_swap_tolerance!r}"
            )
        disabling = (
            "absorb_region_scale",
            "overlap_scale",
            "fragment_region_scale",
            "compose_region_scale",
            "tentative_cost",
            "association_extent_scale",
            "association_axis_weight",
            "replaced_region_scale",
            "merge_min_translation",
            "merge_min_rotation",
        )
        for name in disabling:
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0 (0 disables), got {value!r}")
        counts = {
            "max_missing": 0,
            "merge_window": 2,
            "split_frames": 1,
            "bp_iterations": 1,
            "confirm_frames": 1,
            "overlap_frames": 1,
            "contact_window": 1,
            "confirm_part_frames": 1,
            "published_missing": 0,
        }
        for name, low in counts.items():
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        for name in ("bp_min_observations", "fragment_voxels"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class PartState:
    """One part (node) of the model.

    Attributes:
        id: stable part id (never reused).
        group: connected component (object) of its latest observation.
        semi_axes: (3,) semi-axis lengths along the body x, y, z axes, metres (for a part made
            of several sub-volumes: of their moment ellipsoid).
        position: (3,) mean position of the body origin in the world, metres.
        rotation: (3, 3) mean orientation, body → world (columns = body axes).
        covariance: (6, 6) pose covariance over (x, y, z, rotation vector about world x, y, z),
            m² / rad².
        velocity: (3,) mean velocity, m/s.
        observation_count: frames in which the part was observed.
        frames_missing: consecutive frames without an observation (0 when seen this frame).
    """

    id: int
    group: int
    semi_axes: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    covariance: np.ndarray
    velocity: np.ndarray
    observation_count: int
    frames_missing: int


@dataclass(frozen=True)
class ConnectionState:
    """One connection (edge) of the model between parts ``part_a < part_b``.

    Attributes:
        part_a, part_b: the part ids.
        joint_in_a, joint_in_b: (3,) joint centre in each part's body frame, metres.
        joint_world: (3,) midpoint of the two in the world, metres (refined poses).
        joint_residual: distance between the joint seen from the two parts at the latest frame
            both were observed (Kalman poses, before BP), metres.
        relative_rotation: (3, 3) mean of ``R_a^T R_b``.
        relative_translation: (3,) mean of ``R_a^T (c_b - c_a)``, metres.
        relative_covariance: (6, 6) covariance of the deviation (translation in a's frame,
            rotation vector of ``mean^T R_a^T R_b``), m² / rad².
        probability: probability that the connection is real.
        observation_count: frames in which both parts were observed since it was created.
        support: frames in which the two parts were seen in contact (the evidence the
            spanning tree maximizes).
    """

    part_a: int
    part_b: int
    joint_in_a: np.ndarray
    joint_in_b: np.ndarray
    joint_world: np.ndarray
    joint_residual: float
    relative_rotation: np.ndarray
    relative_translation: np.ndarray
    relative_covariance: np.ndarray
    probability: float
    observation_count: int
    support: int


@dataclass(frozen=True)
class ModelState:
    """The model after one frame.

    Attributes:
        stamp_ns: stamp of the frame, nanoseconds.
        frame_count: frames processed so far.
        parts: the published parts (confirmed and seen within ``published_missing`` frames) in
            increasing id order.
        connections: the published (confirmed, spanning-tree) connections between published
            parts, sorted by ``(part_a, part_b)``.
        association: track id of each input ellipsoid, indexed like the ``ellipsoids`` argument
            of the update (parts merged together share an id). A tentative track's id is not
            among ``parts`` yet; it keeps that id when it is confirmed.
    """

    stamp_ns: int
    frame_count: int
    parts: tuple[PartState, ...]
    connections: tuple[ConnectionState, ...]
    association: tuple[int, ...]

    def part(self, part_id: int) -> PartState:
        """The part with id ``part_id``; KeyError if there is none."""
        for p in self.parts:
            if p.id == part_id:
                return p
        raise KeyError(part_id)


@dataclass
class _Component:
    """A sub-volume of a part: one ellipsoid of the decomposition, rigid in the part's frame."""

    translation: np.ndarray  # (3,) centre in the part frame
    rotation: np.ndarray  # (3, 3) axes in the part frame
    semi_axes: np.ndarray  # (3,) along its own axes
    count: int = 1
    moving_frames: int = 0  # consecutive frames of relative motion (criterion D)


@dataclass
class _Part:
    id: int
    group: int
    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray
    covariance: np.ndarray  # (9, 9) over (dc, dθ, dv)
    components: list[_Component]
    observation_count: int = 1
    frames_missing: int = 0
    confirmed: bool = False  # matched in confirm_part_frames frames; tentative until then
    # Pose at the end of the last frame the part was seen (hold_unseen_pose); a part is seen
    # in the frame that creates it.
    seen_position: np.ndarray = field(init=False)
    seen_rotation: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.seen_position = self.position.copy()
        self.seen_rotation = self.rotation.copy()

    def semi_axes(self, swap_tolerance: float) -> np.ndarray:
        if len(self.components) == 1:
            return self.components[0].semi_axes
        _, _, lengths = combined_shape(
            np.array([c.translation for c in self.components]),
            np.array([c.rotation for c in self.components]),
            np.array([c.semi_axes for c in self.components]),
            np.eye(3),
            swap_tolerance=swap_tolerance,
        )
        return lengths


@dataclass
class _Connection:
    part_a: int
    part_b: int
    joint_in_a: np.ndarray
    joint_in_b: np.ndarray
    normal: np.ndarray  # (6, 6) least-squares normal matrix of (p_a, p_b)
    rhs: np.ndarray  # (6,)
    probability: float
    relative_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    relative_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    relative_covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    residual: float = 0.0
    observation_count: int = 0
    # (relative translation, relative rotation, part a's centre, part a's rotation) per frame
    window: deque[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=deque
    )
    last_contact: int = -1  # frame index of the latest observed contact
    support: int = 0  # frames with an observed contact


class LooseLimbedModel:
    """The part graph over time; feed it one decomposition per frame with :meth:`update`.

    Deterministic: no randomness, parts and connections are processed in id order.
    """

    def __init__(self, params: LooseLimbedParams | None = None) -> None:
        self.params = params if params is not None else LooseLimbedParams()
        self._parts: dict[int, _Part] = {}
        self._connections: dict[tuple[int, int], _Connection] = {}
        self._next_id = 0
        self._frame = 0
        self._overlap: dict[tuple[int, int], int] = {}
        self._stamp_ns: int | None = None

    # ------------------------------------------------------------------ public

    def update(
        self, stamp_ns: int, ellipsoids: Sequence[Ellipsoid], joints: Sequence[Joint]
    ) -> ModelState:
        """Fold one frame's decomposition into the model.

        Args:
            stamp_ns: capture stamp, nanoseconds; must increase from frame to frame.
            ellipsoids: the frame's ellipsoids (world frame, metres).
            joints: the frame's joints; ``ellipsoid_a`` / ``ellipsoid_b`` refer to
                :attr:`Ellipsoid.id` of ``ellipsoids``.

        Returns:
            The model after this frame.
        """
        if self._stamp_ns is not None and stamp_ns <= self._stamp_ns:
            raise ValueError(f"stamp_ns must increase, got {stamp_ns!r} after {self._stamp_ns!r}")
        index_of = {int(e.id): i for i, e in enumerate(ellipsoids)}
        if len(index_of) != len(ellipsoids):
            raise ValueError(
                f"ellipsoids must have distinct ids, got {[e.id for e in ellipsoids]!r}"
            )
        for j in joints:
            for name in ("ellipsoid_a", "ellipsoid_b"):
                if getattr(j, name) not in index_of:
                    raise ValueError(
                        f"joint {j.id!r} {name} names no ellipsoid: {getattr(j, name)!r}"
                    )
        dt = None if self._stamp_ns is None else (stamp_ns - self._stamp_ns) * 1e-9
        self._stamp_ns = stamp_ns

        obs_c = np.array([np.asarray(e.center, float) for e in ellipsoids]).reshape(-1, 3)
        obs_sa = np.array([e.semi_axes for e in ellipsoids]).reshape(-1, 3)
        obs_r = np.array([_right_handed(e.rotation) for e in ellipsoids]).reshape(-1, 3, 3)
        weights = np.array([max(int(e.n_voxels), 1) for e in ellipsoids], dtype=float)

        if dt is not None:
            for part in self._parts.values():
                self._predict(part, dt)
        fragment = weights < self.params.fragment_voxels
        matches = self._associate(obs_c, obs_sa, obs_r, ~fragment, set(self._parts))
        self._compose(matches, obs_c, obs_sa, obs_r, weights, fragment)
        # ellipsoid index → (part id, component index)
        assigned: dict[int, tuple[int, int]] = {}
        observed: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
        self._observe_all(matches, assigned, observed, obs_c, obs_sa, obs_r, weights, ellipsoids)
        self._absorb(assigned, obs_c, fragment, set(observed))
        # Second pass: what is left (mostly fragments) may still be a part that the first pass
        # did not see (a small part, or one whose large ellipsoid was missing this frame).
        left = np.array([e not in assigned for e in range(len(ellipsoids))], dtype=bool)
        unseen = set(self._parts) - set(observed)
        late = self._associate(obs_c, obs_sa, obs_r, left, unseen)
        self._observe_all(late, assigned, observed, obs_c, obs_sa, obs_r, weights, ellipsoids)
        for e in range(len(ellipsoids)):
            if e not in assigned:
                pid = self._new_part(obs_c[e], obs_r[e], obs_sa[e], int(ellipsoids[e].group))
                assigned[e] = (pid, 0)
                observed[pid] = {0: (obs_c[e], self._parts[pid].rotation)}
        for pid, part in self._parts.items():
            part.frames_missing = 0 if pid in observed else part.frames_missing + 1
            part.confirmed |= part.observation_count >= self.params.confirm_part_frames
        for pid in [
            p for p, part in self._parts.items() if part.frames_missing > self.params.max_missing
        ]:
            self._remove_part(pid)

        contacts = self._contacts(joints, index_of, assigned)
        self._update_connections(contacts, set(observed))
        if self.params.enable_bp:
            self._belief_propagation()
        self._split(observed, assigned, _ellipsoid_joints(joints, index_of))
        self._drop_connections()
        self._merge(assigned)
        self._merge_overlapping(assigned, set(observed))
        for part in self._parts.values():
            if part.frames_missing == 0:
                part.seen_position = part.position.copy()
                part.seen_rotation = part.rotation.copy()
        self._frame += 1
        return self._state(stamp_ns, assigned, len(ellipsoids))

    # --------------------------------------------------------------- tracking

    def _predict(self, part: _Part, dt: float) -> None:
        p = self.params
        part.position = part.position + dt * part.velocity
        f = np.eye(9)
        f[0:3, 6:9] = dt * np.eye(3)
        q = np.zeros((9, 9))
        a2 = p.acceleration_noise**2
        q[0:3, 0:3] = a2 * dt**3 / 3 * np.eye(3)
        q[0:3, 6:9] = q[6:9, 0:3] = a2 * dt**2 / 2 * np.eye(3)
        q[6:9, 6:9] = a2 * dt * np.eye(3)
        q[3:6, 3:6] = p.rotation_noise**2 * dt * np.eye(3)
        part.covariance = f @ part.covariance @ f.T + q

    def _slots(self) -> list[tuple[int, int]]:
        return [
            (pid, k)
            for pid in sorted(self._parts)
            for k in range(len(self._parts[pid].components))
        ]

    def _observe_all(
        self,
        matches: dict[int, dict[int, int]],
        assigned: dict[int, tuple[int, int]],
        observed: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]],
        obs_c: np.ndarray,
        obs_sa: np.ndarray,
        obs_r: np.ndarray,
        weights: np.ndarray,
        ellipsoids: Sequence[Ellipsoid],
    ) -> None:
        """Record the matches in ``assigned`` and Kalman-update each matched part."""
        for pid in sorted(matches):
            for k, e in matches[pid].items():
                assigned[e] = (pid, k)
            observed[pid] = self._observe(
                self._parts[pid], matches[pid], obs_c, obs_sa, obs_r, weights, ellipsoids
            )

    def _associate(
        self,
        obs_c: np.ndarray,
        obs_sa: np.ndarray,
        obs_r: np.ndarray,
        allowed: np.ndarray,
        part_ids: set[int],
    ) -> dict[int, dict[int, int]]:
        """Hungarian assignment of ellipsoids to part sub-volumes → {part: {component: index}}.

        Only the ellipsoids flagged in ``allowed`` (bool (N,)) and the sub-volumes of the parts
        in ``part_ids`` take part.
        """
        p = self.params
        slots = [slot for slot in self._slots() if slot[0] in part_ids]
        matches: dict[int, dict[int, int]] = {}
        if not slots or not np.any(allowed):
            return matches
        _, pred_c, pred_r, pred_sa = self._region_slots(slots)
        scale2 = np.array(
            [
                p.association_position_scale**2 + np.trace(self._parts[pid].covariance[:3, :3]) / 3
                for pid, _ in slots
            ]
        )
        # Offsets in each predicted sub-volume's axes, scaled per axis (extent term).
        local = np.einsum("esi,sij->esj", obs_c[:, None, :] - pred_c[None, :, :], pred_r)
        axis_scale2 = scale2[:, None] + (p.association_extent_scale * pred_sa) ** 2
        d2 = np.sum(local**2 / axis_scale2[None, :, :], axis=2)
        # Sorted lengths: the shape cost must not depend on the (ambiguous) axis order.
        log_obs = np.log(np.sort(obs_sa, axis=1))
        log_pred = np.log(np.sort(pred_sa, axis=1))
        shape = np.sum((log_obs[:, None, :] - log_pred[None, :, :]) ** 2, axis=2)
        cost = d2 + shape / p.association_shape_scale**2
        if p.association_axis_weight > 0:
            obs_sorted = np.sort(obs_sa, axis=1)
            pred_sorted = np.sort(pred_sa, axis=1)
            obs_long = obs_r[np.arange(len(obs_r)), :, np.argmax(obs_sa, axis=1)]
            pred_long = pred_r[np.arange(len(slots)), :, np.argmax(pred_sa, axis=1)]
            elongation = np.minimum(
                1 - obs_sorted[:, 1, None] / obs_sorted[:, 2, None],
                (1 - pred_sorted[:, 1] / pred_sorted[:, 2])[None, :],
            )
            sin2 = 1 - (obs_long @ pred_long.T) ** 2
            cost = cost + p.association_axis_weight * elongation * sin2
        tentative = np.array([not self._parts[pid].confirmed for pid, _ in slots])
        # The gate applies to the match itself; the preference for confirmed tracks only
        # decides between matches that pass it.
        gated = np.where(
            (cost <= p.gate_cost) & allowed[:, None],
            cost + p.tentative_cost * tentative[None, :],
            _FORBIDDEN,
        )
        rows, cols = linear_sum_assignment(gated)
        for e, s in zip(rows, cols):
            if gated[e, s] < _FORBIDDEN:
                pid, k = slots[s]
                matches.setdefault(pid, {})[k] = int(e)
        return matches

    def _compose(
        self,
        matches: dict[int, dict[int, int]],
        obs_c: np.ndarray,
        obs_sa: np.ndarray,
        obs_r: np.ndarray,
        weights: np.ndarray,
        fragment: np.ndarray,
    ) -> None:
        """A one-ellipsoid part whose region now holds two ellipsoids becomes a composed part.

        This is the 3D analogue of Kakadiaris & Metaxas' parametric composition (§3.2): the two
        sub-volumes are kept rigid in the part frame until criterion D (relative motion, see
        :meth:`_split`) says they are two parts.
        """
        if self.params.compose_region_scale == 0:
            return
        taken = {e for m in matches.values() for e in m.values()}
        for pid in sorted(self._parts):
            part = self._parts[pid]
            if len(part.components) != 1:
                continue
            lengths = part.components[0].semi_axes
            volume = float(np.prod(lengths))
            local = (obs_c - part.position) @ part.rotation / lengths
            inside = np.linalg.norm(local, axis=1) <= self.params.compose_region_scale
            smaller = np.prod(obs_sa, axis=1) < volume
            own = set(matches.get(pid, {}).values())
            candidates = [
                e
                for e in range(len(obs_c))
                if (e in own or e not in taken) and inside[e] and smaller[e] and not fragment[e]
            ]
            if len(candidates) < 2 or not (set(candidates) - own):
                continue
            # The two largest sub-volumes; stable order keeps ties deterministic.
            chosen = sorted(sorted(candidates, key=lambda e: -weights[e])[:2])
            rots, lens = [], []
            for e in chosen:
                r, sa = resolve_axes(
                    obs_r[e],
                    obs_sa[e],
                    part.rotation,
                    swap_tolerance=self.params.axis_swap_tolerance,
                )
                rots.append(r)
                lens.append(sa)
            center, rotation, _ = combined_shape(
                obs_c[chosen],
                np.array(rots),
                np.array(lens),
                part.rotation,
                swap_tolerance=self.params.axis_swap_tolerance,
            )
            self._reframe(pid, center, rotation)
            part.components = [
                _Component(rotation.T @ (obs_c[e] - center), rotation.T @ r, sa)
                for e, r, sa in zip(chosen, rots, lens)
            ]
            matches[pid] = {0: chosen[0], 1: chosen[1]}
            taken.update(chosen)

    def _observe(
        self,
        part: _Part,
        comp_matches: dict[int, int],
        obs_c: np.ndarray,
        obs_sa: np.ndarray,
        obs_r: np.ndarray,
        weights: np.ndarray,
        ellipsoids: Sequence[Ellipsoid],
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Kalman update of a part from its matched sub-volumes → {component: observed pose}."""
        p = self.params
        poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        part_c, part_r, w = [], [], []
        for k in sorted(comp_matches):
            e = comp_matches[k]
            comp = part.components[k]
            reference = part.rotation @ comp.rotation
            r, sa = resolve_axes(
                obs_r[e], obs_sa[e], reference, swap_tolerance=p.axis_swap_tolerance
            )
            poses[k] = (obs_c[e], r)
            # The part pose this sub-volume implies: R_part = R Q^T, c_part = c - R_part t.
            rp = r @ comp.rotation.T
            part_r.append(rp)
            part_c.append(obs_c[e] - rp @ comp.translation)
            w.append(weights[e])
            alpha = max(1.0 / (comp.count + 1), p.shape_smoothing)
            comp.semi_axes = (1 - alpha) * comp.semi_axes + alpha * sa
            comp.count += 1
        wts = np.array(w) / np.sum(w)
        z_c = wts @ np.array(part_c)
        z_r = chordal_mean(np.array(part_r), wts)
        n = len(comp_matches)
        noise = np.diag([p.position_std**2] * 3 + [p.rotation_std**2] * 3) / n
        innovation = np.concatenate([z_c - part.position, log_so3(z_r @ part.rotation.T)])
        cov = part.covariance
        s = cov[:6, :6] + noise
        gain = np.linalg.solve(s, cov[:6, :]).T
        dx = gain @ innovation
        part.position = part.position + dx[:3]
        part.rotation = exp_so3(dx[3:6]) @ part.rotation
        part.velocity = part.velocity + dx[6:]
        keep = np.eye(9)
        keep[:, :6] -= gain
        cov = keep @ cov
        part.covariance = 0.5 * (cov + cov.T)
        part.observation_count += 1
        part.group = int(ellipsoids[comp_matches[min(comp_matches)]].group)
        return poses

    def _absorb(
        self,
        assigned: dict[int, tuple[int, int]],
        obs_c: np.ndarray,
        fragment: np.ndarray,
        observed: set[int],
    ) -> None:
        """Give each left-over ellipsoid to the part whose sub-volume contains its centre.

        A decomposition that over-segments cuts a limb at different places in every frame, so
        the pieces of one rigid part slide along it and a one-to-one assignment leaves some of
        them over. A left-over ellipsoid inside a part's region (a sub-volume scaled by
        ``fragment_region_scale`` for a fragment, ``absorb_region_scale`` otherwise; 0: never)
        at the refined pose is that part's: it takes the part's id in the association (its
        voxels are the part's) without moving the part's pose, and starts no new part. The
        component index of such an ellipsoid is -1.
        """
        p = self.params
        left = [e for e in range(len(obs_c)) if e not in assigned]
        if not left or not self._parts:
            return
        if p.absorb_region_scale == 0 and p.fragment_region_scale == 0:
            return
        owners, centers, axes, lengths = self._region_slots()
        # Only parts observed this frame: their region is at a refined pose (a part that is not
        # may be removed at this frame's end).
        seen = np.isin(owners, sorted(observed))
        if not np.any(seen):
            return
        owners, centers, axes, lengths = owners[seen], centers[seen], axes[seen], lengths[seen]
        offsets = obs_c[left][:, None, :] - centers[None, :, :]
        local = np.einsum("esi,sij->esj", offsets, axes) / lengths[None, :, :]
        radius = np.linalg.norm(local, axis=2)
        # argmin takes the first of equal radii: slots are in id order, so ties are stable.
        best = np.argmin(radius, axis=1)
        for row, e in enumerate(left):
            limit = p.fragment_region_scale if fragment[e] else p.absorb_region_scale
            if limit > 0 and radius[row, best[row]] <= limit:
                assigned[e] = (int(owners[best[row]]), -1)

    def _new_part(
        self, center: np.ndarray, rotation: np.ndarray, semi_axes: np.ndarray, group: int
    ) -> int:
        p = self.params
        pid = self._next_id
        self._next_id += 1
        cov = np.diag(
            [p.position_std**2] * 3 + [p.rotation_std**2] * 3 + [p.initial_velocity_std**2] * 3
        )
        self._parts[pid] = _Part(
            pid,
            group,
            center.copy(),
            rotation.copy(),
            np.zeros(3),
            cov,
            [_Component(np.zeros(3), np.eye(3), semi_axes.copy())],
        )
        return pid

    def _remove_part(self, pid: int) -> None:
        del self._parts[pid]
        for key in [k for k in self._connections if pid in k]:
            del self._connections[key]

    # ------------------------------------------------------------ connections

    def _contacts(
        self,
        joints: Sequence[Joint],
        index_of: dict[int, int],
        assigned: dict[int, tuple[int, int]],
    ) -> dict[tuple[int, int], np.ndarray]:
        """Observed joints between distinct parts → {(part_a, part_b): mean position}."""
        positions: dict[tuple[int, int], list[np.ndarray]] = {}
        for j in joints:
            pa = assigned[index_of[j.ellipsoid_a]][0]
            pb = assigned[index_of[j.ellipsoid_b]][0]
            if pa != pb:
                key = (min(pa, pb), max(pa, pb))
                positions.setdefault(key, []).append(np.asarray(j.position, float))
        return {k: np.mean(v, axis=0) for k, v in sorted(positions.items())}

    def _new_connection(self, key: tuple[int, int], joint_world: np.ndarray) -> None:
        a, b = self._parts[key[0]], self._parts[key[1]]
        pa = a.rotation.T @ (joint_world - a.position)
        pb = b.rotation.T @ (joint_world - b.position)
        lam = self.params.joint_prior_weight
        self._connections[key] = _Connection(
            key[0],
            key[1],
            pa,
            pb,
            lam * np.eye(6),
            lam * np.concatenate([pa, pb]),
            self.params.initial_probability,
        )

    def _update_connections(
        self, contacts: dict[tuple[int, int], np.ndarray], observed: set[int]
    ) -> None:
        p = self.params
        for key, position in contacts.items():
            if key not in self._connections:
                self._new_connection(key, position)
            self._connections[key].last_contact = self._frame
        for key in sorted(self._connections):
            conn = self._connections[key]
            if key[0] not in observed or key[1] not in observed:
                continue
            a, b = self._parts[key[0]], self._parts[key[1]]
            ra, rb, ca, cb = a.rotation, b.rotation, a.position, b.position
            # Joint centre (Kakadiaris & Metaxas §4): min Σ_t ||R_a p_a + c_a - R_b p_b - c_b||²
            # over (p_a, p_b), normal equations accumulated with forgetting, plus a pull toward
            # the observed joint positions (see ``joint_prior_weight``: the orientations are
            # noisy, so the fixed point alone drifts).
            rab = ra.T @ rb
            y = cb - ca
            if key in contacts or not p.joint_contact_only:
                normal = np.block([[np.eye(3), -rab], [-rab.T, np.eye(3)]])
                rhs = np.concatenate([ra.T @ y, -rb.T @ y])
                conn.normal = p.joint_forgetting * conn.normal + normal
                conn.rhs = p.joint_forgetting * conn.rhs + rhs
                if key in contacts:
                    j = contacts[key]
                    lam = p.joint_prior_weight
                    conn.normal += lam * np.eye(6)
                    conn.rhs += lam * np.concatenate([ra.T @ (j - ca), rb.T @ (j - cb)])
                solution = np.linalg.solve(conn.normal, conn.rhs)
                conn.joint_in_a, conn.joint_in_b = solution[:3], solution[3:]
            conn.residual = float(
                np.linalg.norm(ra @ conn.joint_in_a + ca - rb @ conn.joint_in_b - cb)
            )
            self._update_relative(conn, rab, ra.T @ y, ca, ra)
            if key in contacts:
                conn.support += 1
            # Binary Bayes filter on "the connection is real", evidence = small residual.
            odds = conn.probability / (1 - conn.probability)
            if conn.residual <= p.residual_threshold:
                odds *= p.hit_rate / p.false_hit_rate
            else:
                odds *= (1 - p.hit_rate) / (1 - p.false_hit_rate)
            conn.probability = float(
                np.clip(odds / (1 + odds), p.probability_clip, 1 - p.probability_clip)
            )

    def _update_relative(
        self,
        conn: _Connection,
        rel_r: np.ndarray,
        rel_t: np.ndarray,
        center_a: np.ndarray,
        rotation_a: np.ndarray,
    ) -> None:
        p = self.params
        conn.observation_count += 1
        alpha = max(1.0 / conn.observation_count, p.relative_smoothing)
        if conn.observation_count == 1:
            conn.relative_rotation, conn.relative_translation = rel_r, rel_t
        else:
            step = log_so3(conn.relative_rotation.T @ rel_r)
            conn.relative_rotation = conn.relative_rotation @ exp_so3(alpha * step)
            conn.relative_translation = conn.relative_translation + alpha * (
                rel_t - conn.relative_translation
            )
            dev = np.concatenate(
                [rel_t - conn.relative_translation, log_so3(conn.relative_rotation.T @ rel_r)]
            )
            conn.relative_covariance = (1 - alpha) * conn.relative_covariance + alpha * np.outer(
                dev, dev
            )
        conn.window.append((rel_t, rel_r, center_a, rotation_a))
        while len(conn.window) > p.merge_window:
            conn.window.popleft()

    def _drop_connections(self) -> None:
        """Drop the connections the data violate (probability) or no longer show (contact).

        A connection is evidence that two parts touch at a joint; when the parts have not been
        seen in contact for ``contact_window`` frames, the evidence is gone (two balls that
        touched once, a hand that brushed a thigh) and so is the connection.
        """
        p = self.params
        for key in [
            k
            for k, c in self._connections.items()
            if c.probability < p.drop_probability
            or self._frame - c.last_contact >= p.contact_window
        ]:
            del self._connections[key]

    def _tree(self, part_ids: set[int]) -> set[tuple[int, int]]:
        """The confirmed connections of a maximum spanning forest over their support.

        Only connections between two parts of ``part_ids`` take part: the confirmed parts for
        BP (a part unseen for a few frames still gets its neighbours' messages), the published
        ones for the output (the tree then spans what is published).

        An articulated object's kinematic structure is a tree: every part hangs from one
        parent. The contact graph has cycles (parts touching without being articulated: a hand
        on the hip, two thighs, fragments of one part that touch several neighbours), so the
        published structure keeps, in each connected group, the spanning tree of largest total
        support (frames of observed contact) — Kruskal, heaviest first. With
        support read as evidence for each edge, that is the tree-structured model the data
        support best, as Chow & Liu (1968) pick the tree of largest pairwise information. Ties
        go to the higher probability, then the smaller key (deterministic).
        """
        p = self.params
        confirmed = sorted(
            (
                key
                for key, c in self._connections.items()
                if c.support >= p.confirm_frames and key[0] in part_ids and key[1] in part_ids
            ),
            key=lambda k: (-self._connections[k].support, -self._connections[k].probability, k),
        )
        root = {pid: pid for pid in sorted(part_ids)}

        def find(pid: int) -> int:
            while root[pid] != pid:
                root[pid] = root[root[pid]]
                pid = root[pid]
            return pid

        tree: set[tuple[int, int]] = set()
        for a, b in confirmed:
            ra, rb = find(a), find(b)
            if ra != rb:
                root[max(ra, rb)] = min(ra, rb)
                tree.add((a, b))
        return tree

    # ---------------------------------------------------------- refinement

    def _belief_propagation(self) -> None:
        """Gaussian BP over the connections; refines every connected part's belief in place.

        The Kalman beliefs are the node potentials; each usable connection contributes the
        linearized joint-coincidence factor r = R_a p_a + c_a - R_b p_b - c_b (Jacobians
        [I, -[R_a p_a]×] and [-I, [R_b p_b]×]) and the relative-orientation factor
        e = log(M^T R_a^T R_b) (Jacobians -R_b^T and R_b^T on the rotation parts).
        The messages then act as a pseudo-measurement on each part's full state, so velocity
        and covariance stay consistent.
        """
        p = self.params
        ids = sorted(self._parts)
        tree = self._tree({pid for pid in ids if self._parts[pid].confirmed})
        usable = [
            c
            for key, c in sorted(self._connections.items())
            if key in tree
            and c.probability >= p.bp_min_probability
            and c.observation_count >= p.bp_min_observations
        ]
        if not usable:
            return
        index = {pid: i for i, pid in enumerate(ids)}
        node_j = np.array([np.linalg.inv(self._parts[pid].covariance[:6, :6]) for pid in ids])
        edges = np.array([[index[c.part_a], index[c.part_b]] for c in usable], dtype=np.intp)
        lam = np.empty((len(usable), 12, 12))
        eta = np.empty((len(usable), 12))
        for n, c in enumerate(usable):
            a, b = self._parts[c.part_a], self._parts[c.part_b]
            qa, qb = a.rotation @ c.joint_in_a, b.rotation @ c.joint_in_b
            jac = np.zeros((6, 12))
            jac[:3, 0:3] = np.eye(3)
            jac[:3, 3:6] = -skew(qa)
            jac[:3, 6:9] = -np.eye(3)
            jac[:3, 9:12] = skew(qb)
            jac[3:, 3:6] = -b.rotation.T
            jac[3:, 9:12] = b.rotation.T
            r0 = np.concatenate(
                [
                    qa + a.position - qb - b.position,
                    log_so3(c.relative_rotation.T @ a.rotation.T @ b.rotation),
                ]
            )
            info = np.zeros((6, 6))
            info[:3, :3] = np.eye(3) / p.joint_std**2
            info[3:, 3:] = np.linalg.inv(
                c.relative_covariance[3:, 3:] + p.relative_rotation_floor**2 * np.eye(3)
            )
            lam[n] = jac.T @ info @ jac
            eta[n] = -jac.T @ info @ r0
        j_in, h_in = gaussian_bp(node_j, edges, lam, eta, iterations=p.bp_iterations)
        for i, pid in enumerate(ids):
            if not np.any(j_in[i]):
                continue
            part = self._parts[pid]
            info = np.linalg.inv(part.covariance)
            info[:6, :6] += j_in[i]
            cov = np.linalg.inv(info)
            cov = 0.5 * (cov + cov.T)
            dx = cov[:, :6] @ h_in[i]
            part.covariance = cov
            part.position = part.position + dx[:3]
            part.rotation = exp_so3(dx[3:6]) @ part.rotation
            part.velocity = part.velocity + dx[6:]

    # ------------------------------------------------------------- structure

    def _reframe(self, pid: int, center: np.ndarray, rotation: np.ndarray) -> None:
        """Move a part's body frame to (center, rotation) without moving anything in the world.

        Sub-volumes and connection points are re-expressed; the joint least squares restarts
        from the re-expressed points, the relative statistics from scratch.
        """
        part = self._parts[pid]
        old_c, old_r = part.position, part.rotation
        to_new = rotation.T @ old_r
        for comp in part.components:
            comp.translation = rotation.T @ (old_r @ comp.translation + old_c - center)
            comp.rotation = to_new @ comp.rotation
        part.position, part.rotation = center.copy(), rotation.copy()
        for key in sorted(self._connections):
            if pid not in key:
                continue
            conn = self._connections[key]
            if key[0] == pid:
                conn.joint_in_a = rotation.T @ (old_r @ conn.joint_in_a + old_c - center)
            else:
                conn.joint_in_b = rotation.T @ (old_r @ conn.joint_in_b + old_c - center)
            self._restart(conn)

    def _split(
        self,
        observed: dict[int, dict[int, tuple[np.ndarray, np.ndarray]]],
        assigned: dict[int, tuple[int, int]],
        ellipsoid_joints: dict[tuple[int, int], np.ndarray],
    ) -> None:
        """Criteria C/D: split off a sub-volume that keeps moving relative to the others."""
        p = self.params
        for pid in sorted(observed):
            part = self._parts.get(pid)
            if part is None or len(part.components) < 2:
                continue
            poses = observed[pid]
            seen = sorted(poses)
            if len(seen) < 2:
                continue
            ref = seen[0]
            cr, rr = poses[ref]
            qr, tr = part.components[ref].rotation, part.components[ref].translation
            for k in seen[1:]:
                comp = part.components[k]
                ck, rk = poses[k]
                d_t = np.linalg.norm(rr.T @ (ck - cr) - qr.T @ (comp.translation - tr))
                d_r = np.linalg.norm(log_so3((qr.T @ comp.rotation).T @ rr.T @ rk))
                moving = d_t > p.split_translation_tolerance or d_r > p.split_rotation_tolerance
                comp.moving_frames = comp.moving_frames + 1 if moving else 0
            splitting = [k for k in seen[1:] if part.components[k].moving_frames >= p.split_frames]
            if not splitting:
                continue
            k = splitting[0]
            comp = part.components.pop(k)
            ck, rk = poses[k]
            pair = sorted(e for e, q in assigned.items() if q in ((pid, k), (pid, ref)))
            new_id = self._new_part(ck, rk, comp.semi_axes, part.group)
            self._parts[new_id].covariance[:6, :6] = part.covariance[:6, :6]
            self._parts[new_id].velocity = part.velocity.copy()
            # The split-off sub-volume was observed as long as the composed part was.
            self._parts[new_id].confirmed = part.confirmed
            # Re-point the association: the split sub-volume's ellipsoid → the new part; the
            # remaining components shift down by one index after the pop.
            for e, (qpid, qk) in list(assigned.items()):
                if qpid == pid and qk == k:
                    assigned[e] = (new_id, 0)
                elif qpid == pid and qk > k:
                    assigned[e] = (pid, qk - 1)
            self._hand_over_connections(pid, new_id, ck)
            if len(part.components) == 1:
                rest = part.components[0]
                self._reframe(
                    pid,
                    part.position + part.rotation @ rest.translation,
                    part.rotation @ rest.rotation,
                )
            key = (pid, new_id)
            # The joint of the two sub-volumes if the decomposition saw one, else the midpoint
            # of the two centres; the least squares moves it to the rotation centre.
            joint = ellipsoid_joints.get((pair[0], pair[-1]))
            if joint is None:
                joint = 0.5 * (ck + part.position + part.rotation @ part.components[0].translation)
            self._new_connection(key, joint)
            self._connections[key].last_contact = self._frame

    def _hand_over_connections(self, pid: int, new_id: int, split_center: np.ndarray) -> None:
        """Give the split-off part the connections whose joint lies nearer its sub-volume."""
        part = self._parts[pid]
        centers = [part.position + part.rotation @ c.translation for c in part.components]
        new = self._parts[new_id]
        for key in sorted(self._connections):
            if pid not in key:
                continue
            conn = self._connections[key]
            local = conn.joint_in_a if key[0] == pid else conn.joint_in_b
            world = part.position + part.rotation @ local
            rest = min(float(np.linalg.norm(world - c)) for c in centers)
            if np.linalg.norm(world - split_center) >= rest:
                continue
            other = key[1] if key[0] == pid else key[0]
            new_key = (min(other, new_id), max(other, new_id))
            del self._connections[key]
            o = self._parts[other]
            in_new = new.rotation.T @ (world - new.position)
            in_other = o.rotation.T @ (world - o.position)
            conn.part_a, conn.part_b = new_key
            conn.joint_in_a, conn.joint_in_b = (
                (in_new, in_other) if new_key[0] == new_id else (in_other, in_new)
            )
            self._restart(conn)
            self._connections[new_key] = conn

    def _restart(self, conn: _Connection) -> None:
        """Restart a connection's statistics after one of its body frames changed."""
        lam = self.params.joint_prior_weight
        conn.normal = lam * np.eye(6)
        conn.rhs = lam * np.concatenate([conn.joint_in_a, conn.joint_in_b])
        conn.relative_covariance = np.zeros((6, 6))
        conn.observation_count = 0
        conn.window.clear()

    def _merge(self, assigned: dict[int, tuple[int, int]]) -> None:
        """Merge touching parts whose relative pose stayed constant over ``merge_window`` while
        they moved."""
        p = self.params
        for key in sorted(self._connections):
            conn = self._connections.get(key)
            if conn is None or conn.last_contact != self._frame:
                continue
            if len(conn.window) < p.merge_window:
                continue
            relative_t, relative_r, center_a, rotation_a = (np.array(v) for v in zip(*conn.window))
            if _spread(relative_t) > p.merge_translation_tolerance:
                continue
            if _rotation_spread(relative_r) > p.merge_rotation_tolerance:
                continue
            if self._moved(center_a, rotation_a, relative_t):
                self._merge_pair(key[0], key[1], assigned)

    def _moved(self, center_a: np.ndarray, rotation_a: np.ndarray, relative_t: np.ndarray) -> bool:
        """Whether a pair moved over a merge window, from part a's world poses (N, 3), (N, 3, 3)
        and b's centre in a's frame (N, 3)."""
        p = self.params
        if p.merge_min_translation == 0 and p.merge_min_rotation == 0:
            return True
        if p.merge_min_translation > 0:
            # Both centres: a part turning about its own centre carries its neighbour round.
            center_b = center_a + np.einsum("nij,nj->ni", rotation_a, relative_t)
            if max(_spread(center_a), _spread(center_b)) >= p.merge_min_translation:
                return True
        # The tolerances bound the relative rotation, so a's orientation is the pair's.
        return p.merge_min_rotation > 0 and _rotation_spread(rotation_a) >= p.merge_min_rotation

    def _region_slots(
        self, slots: list[tuple[int, int]] | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Owner id (S,), world centre (S, 3), axes (S, 3, 3), semi-axes (S, 3) of each slot
        (``(part, component)`` pairs; default: every sub-volume of every part)."""
        slots = self._slots() if slots is None else slots
        owners = np.array([pid for pid, _ in slots], dtype=np.int64)
        centers = np.empty((len(slots), 3))
        axes = np.empty((len(slots), 3, 3))
        lengths = np.empty((len(slots), 3))
        for s, (pid, k) in enumerate(slots):
            part = self._parts[pid]
            comp = part.components[k]
            centers[s] = part.position + part.rotation @ comp.translation
            axes[s] = part.rotation @ comp.rotation
            lengths[s] = comp.semi_axes
        return owners, centers, axes, lengths

    def _merge_overlapping(self, assigned: dict[int, tuple[int, int]], observed: set[int]) -> None:
        """Merge two observed parts whose volumes kept overlapping for ``overlap_frames``.

        Over-segmentation makes two tracks of one rigid piece (a fragment that started its own
        part while its neighbour slid into its place); they move together by construction, so
        the rigid-motion merge would need a full window. A sub-volume centre inside the other
        part's sub-volume, frame after frame, is the stronger and quicker evidence.
        """
        p = self.params
        if p.overlap_scale == 0 or len(self._parts) < 2:
            self._overlap.clear()
            return
        owners, centers, axes, lengths = self._region_slots()
        offsets = centers[:, None, :] - centers[None, :, :]  # [i, j] = centre i - centre j
        local = np.einsum("ijk,jkl->ijl", offsets, axes) / lengths[None, :, :]
        inside = np.linalg.norm(local, axis=2) <= p.overlap_scale
        seen = np.isin(owners, sorted(observed))
        pairs = set()
        for i, j in zip(*np.nonzero(inside & seen[:, None] & seen[None, :])):
            a, b = int(owners[i]), int(owners[j])
            if a != b:
                pairs.add((min(a, b), max(a, b)))
        self._overlap = {k: self._overlap.get(k, 0) + 1 for k in sorted(pairs)}
        for a, b in sorted(self._overlap):
            if self._overlap[(a, b)] < p.overlap_frames:
                continue
            if a not in self._parts or b not in self._parts:
                continue
            if (a, b) not in self._connections:
                self._new_connection(
                    (a, b), 0.5 * (self._parts[a].position + self._parts[b].position)
                )
            self._merge_pair(a, b, assigned)
        self._overlap = {
            k: v for k, v in self._overlap.items() if k[0] in self._parts and k[1] in self._parts
        }

    def _merge_pair(self, keep: int, gone: int, assigned: dict[int, tuple[int, int]]) -> None:
        a, b = self._parts[keep], self._parts[gone]
        worlds = [
            (part.position + part.rotation @ c.translation, part.rotation @ c.rotation, c)
            for part in (a, b)
            for c in part.components
        ]
        center, rotation, _ = combined_shape(
            np.array([w[0] for w in worlds]),
            np.array([w[1] for w in worlds]),
            np.array([w[2].semi_axes for w in worlds]),
            a.rotation,
            swap_tolerance=self.params.axis_swap_tolerance,
        )
        n_a = len(a.components)
        # Connections of the absorbed part move to the kept one, expressed through world points.
        moved: list[tuple[int, np.ndarray, _Connection]] = []
        del self._connections[(min(keep, gone), max(keep, gone))]
        for key in sorted(self._connections):
            if gone not in key:
                continue
            conn = self._connections.pop(key)
            point = conn.joint_in_a if key[0] == gone else conn.joint_in_b
            other = key[1] if key[0] == gone else key[0]
            moved.append((other, b.position + b.rotation @ point, conn))
        self._reframe(keep, center, rotation)
        a.components = [
            _Component(rotation.T @ (w[0] - center), rotation.T @ w[1], w[2].semi_axes, w[2].count)
            for w in worlds
        ]
        a.velocity = 0.5 * (a.velocity + b.velocity)
        a.observation_count = max(a.observation_count, b.observation_count)
        a.confirmed |= b.confirmed
        del self._parts[gone]
        for other, world_point, conn in moved:
            key = (min(keep, other), max(keep, other))
            if key in self._connections:
                continue  # the kept part's own connection to that neighbour wins
            in_keep = rotation.T @ (world_point - center)
            o = self._parts[other]
            in_other = o.rotation.T @ (world_point - o.position)
            conn.part_a, conn.part_b = key
            conn.joint_in_a, conn.joint_in_b = (
                (in_keep, in_other) if key[0] == keep else (in_other, in_keep)
            )
            self._restart(conn)
            self._connections[key] = conn
        for e, (qpid, qk) in list(assigned.items()):
            if qpid == gone:
                assigned[e] = (keep, n_a + qk if qk >= 0 else -1)

    # ------------------------------------------------------------------ output

    def _published(self) -> set[int]:
        """Ids of the parts in the published model: confirmed, and seen recently.

        Tentative tracks (a piece the decomposition cut off for a frame or two) and tracks
        unseen for more than ``published_missing`` frames stay internal, for the association;
        publishing them would count every such track as a part of the object's structure.
        """
        limit = self.params.published_missing
        published = {
            pid
            for pid, part in self._parts.items()
            if part.confirmed and part.frames_missing <= limit
        }
        return published - self._replaced(published)

    def _replaced(self, published: set[int]) -> set[int]:
        """The unseen parts among ``published`` whose place a confirmed part seen this frame
        occupies.

        Held at its last seen pose, such a part is where another track now is: the same piece
        under a second id (its track lost it and another took it over), so publishing both
        would show that piece twice. Its place is occupied when a sub-volume centre of either
        lies within ``replaced_region_scale`` of a sub-volume of the other. Tentative tracks do
        not count: a sliver cut off for a frame would hide a part that is not published again.
        """
        scale = self.params.replaced_region_scale
        held = sorted(pid for pid in published if self._parts[pid].frames_missing > 0)
        seen_slots = [
            slot
            for slot in self._slots()
            if self._parts[slot[0]].frames_missing == 0 and self._parts[slot[0]].confirmed
        ]
        if scale == 0 or not held or not seen_slots:
            return set()
        _, centers, axes, lengths = self._region_slots(seen_slots)
        replaced = set()
        for pid in held:
            part = self._parts[pid]
            for comp in part.components:
                center = part.seen_position + part.seen_rotation @ comp.translation
                rotation = part.seen_rotation @ comp.rotation
                # This sub-volume's centre in each seen one's axes, and theirs in its axes.
                into_seen = np.einsum("sk,skl->sl", center - centers, axes) / lengths
                into_held = (centers - center) @ rotation / comp.semi_axes
                inside = np.minimum(
                    np.linalg.norm(into_seen, axis=1), np.linalg.norm(into_held, axis=1)
                )
                if np.any(inside <= scale):
                    replaced.add(pid)
                    break
        return replaced

    def _published_pose(self, part: _Part) -> tuple[np.ndarray, np.ndarray]:
        if self.params.hold_unseen_pose and part.frames_missing > 0:
            return part.seen_position, part.seen_rotation
        return part.position, part.rotation

    def _state(
        self,
        stamp_ns: int,
        assigned: dict[int, tuple[int, int]],
        n_ellipsoids: int,
    ) -> ModelState:
        tol = self.params.axis_swap_tolerance
        published = self._published()
        pose = {pid: self._published_pose(self._parts[pid]) for pid in published}
        parts = tuple(
            PartState(
                id=pid,
                group=part.group,
                semi_axes=_frozen(part.semi_axes(tol)),
                position=_frozen(pose[pid][0]),
                rotation=_frozen(pose[pid][1]),
                covariance=_frozen(part.covariance[:6, :6]),
                velocity=_frozen(part.velocity),
                observation_count=part.observation_count,
                frames_missing=part.frames_missing,
            )
            for pid, part in sorted(self._parts.items())
            if pid in published
        )
        connections = []
        tree = self._tree(published)
        for key, c in sorted(self._connections.items()):
            if key not in tree:
                continue
            (pos_a, rot_a), (pos_b, rot_b) = pose[key[0]], pose[key[1]]
            world = 0.5 * (rot_a @ c.joint_in_a + pos_a + rot_b @ c.joint_in_b + pos_b)
            connections.append(
                ConnectionState(
                    part_a=key[0],
                    part_b=key[1],
                    joint_in_a=_frozen(c.joint_in_a),
                    joint_in_b=_frozen(c.joint_in_b),
                    joint_world=_frozen(world),
                    joint_residual=float(c.residual),
                    relative_rotation=_frozen(c.relative_rotation),
                    relative_translation=_frozen(c.relative_translation),
                    relative_covariance=_frozen(c.relative_covariance),
                    probability=float(c.probability),
                    observation_count=c.observation_count,
                    support=c.support,
                )
            )
        association = tuple(assigned[e][0] for e in range(n_ellipsoids))
        return ModelState(stamp_ns, self._frame, parts, tuple(connections), association)


def _ellipsoid_joints(
    joints: Sequence[Joint], index_of: dict[int, int]
) -> dict[tuple[int, int], np.ndarray]:
    """Observed joint positions keyed by the sorted pair of ellipsoid indices."""
    out: dict[tuple[int, int], np.ndarray] = {}
    for j in joints:
        a, b = sorted((index_of[j.ellipsoid_a], index_of[j.ellipsoid_b]))
        out[(a, b)] = np.asarray(j.position, dtype=float)
    return out


def _spread(points: np.ndarray) -> float:
    """Largest distance of (N, 3) points from their mean."""
    return float(np.max(np.linalg.norm(points - points.mean(axis=0), axis=1)))


def _rotation_spread(rotations: np.ndarray) -> float:
    """Largest angle of (N, 3, 3) rotations from their chordal mean, radians."""
    mean = chordal_mean(rotations, np.full(len(rotations), 1.0 / len(rotations)))
    return float(np.max(np.linalg.norm(log_so3_batch(mean.T @ rotations), axis=1)))


def _right_handed(rotation: np.ndarray) -> np.ndarray:
    """The rotation with its third axis flipped if the input frame is left-handed."""
    r = np.array(rotation, dtype=float)
    if np.linalg.det(r) < 0:
        r[:, 2] = -r[:, 2]
    return r
