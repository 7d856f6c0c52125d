"""Volume Geometric Decomposition (VGD) of an occupancy grid into ellipsoids and joints.

The occupied voxels of a grid are split into ellipsoids (candidate rigid parts) that keep the
fraction of empty cells inside them small; ellipsoids whose voxels touch are linked by joints.
The algorithm is the one of Simas et al. (2013), section 5 (steps a–d below, see DESIGN §4.2);
every choice the paper leaves open is a field of :class:`DecompositionParams`.

Readings of the paper where it is silent or ambiguous (besides the parameters):

* "Inside" an ellipsoid means the voxel *centre* is inside; the empty-voxel ratio is the share
  of those cells not occupied by any object, cells outside the grid counting as empty.
* The expansion's BFS runs over *free* voxels: occupied and not assigned to an ellipsoid
  (analyzed voxels included: they never seed again, but an ellipsoid may still take them, per
  step c's "not yet been assigned to any ellipsoid"). It stays in the seed's object, and so does
  the inclusion of the voxels inside the ellipsoid, so that every ellipsoid belongs to exactly
  one object (its ``group``).
* BFS levels are counted from the *current* search centre: level k is the set of free voxels at
  most k BFS steps from it, recomputed when the centre moves (that is what makes moving the
  centre "favorable to their growth"). The voxels gathered so far are kept (they only grow), and
  every refit uses all of them.
* The stop on the empty ratio is checked on the refitted ellipsoid before its inclusion step;
  the state kept is the last one that passed, with the voxels gathered up to it.
* An accepted ellipsoid's voxels are the free voxels of its object that it *encloses* (step d:
  "must enclose a minimum number of occupied voxels"); voxels the fit used but the ellipsoid
  does not enclose stay free and may seed again, so every assigned voxel lies inside its
  ellipsoid. A rejected ellipsoid's gathered voxels become analyzed.
* A seed voxel alone is a valid state (its ellipsoid is the lone-voxel sphere), the fallback if
  the very first expansion is already invalid.
* The centre move goes to the gathered voxel nearest the new centre; squared distances within
  1e-9 voxel² of the nearest are ties, taken by the lowest index. Centres often lie exactly
  between voxels, and without the tolerance the last bit of the computed centre would decide.

After step d, by default, three passes that are not in the paper
(:mod:`vgd_ros.core.decomposition.refine`): the cut between every two touching ellipsoids is
moved to the narrowest cross-section between them (``DecompositionParams.move_cuts``), the
branches an ellipsoid's voxels fall apart into across its axes go to the ellipsoids they touch
(``split_branches``), an ellipsoid whose voxels narrow along its long axis is cut there
(``split_narrowings``), and slivers merge into a neighbour that can hold them
(``absorb_voxels``).

Implementation notes:

* The working arrays are cropped to the occupied bounding box, padded with empty voxels on every
  side and flattened in C order, so a voxel's neighbours are ``flat + offset`` with no bounds
  checks.
* The per-voxel loops (the labelling of the objects, the component search, the seed, the
  expansion with its refits and inside tests, the contacts between ellipsoids, the pair loop of
  ``move_cuts``, the refits, the slicings and new owners of ``split_branches``, the profile of
  ``split_narrowings``, the candidate unions of ``absorb_slivers``) are compiled with
  numba: an ellipsoid's in
  :mod:`vgd_ros.core.decomposition.ellipsoid_kernels`, the searches and loops over labels in
  :mod:`vgd_ros.core.decomposition.label_kernels`, the narrowing profile in
  :mod:`vgd_ros.core.decomposition.narrowing_kernels`; this module keeps the loop over components,
  the acceptance and the joints. The kernels evaluate every float expression in the order written
  (no fastmath): results are bit-reproducible on one machine and LAPACK build (the SVD's
  kernels, OpenBLAS's, are chosen per CPU: other CPUs may differ in the last bits of an axis).
* Step a's scan for "the first occupied voxel neither analyzed nor assigned" keeps a position in
  the raster-ordered list of occupied voxels: a voxel never becomes seedable again, so the
  position only moves forward, and each component is found by a BFS from that voxel.
* The ellipsoid of a lone seed voxel is the same for every seed, so its cells are precomputed as
  flat offsets; the many tiny leftover components cost a gather instead of a fit.
* All fits are computed in voxel units relative to the ellipsoid's seed voxel, so shifting the
  occupancy by whole voxels shifts the result exactly (no float drift from large coordinates).

References:
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §5 (algorithm), §6 (parameters:
    minimum ellipsoid size 15 voxels, accepted empty-voxel rate 0.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vgd_ros.core.decomposition import ellipsoid_kernels, label_kernels, refine
from vgd_ros.core.decomposition.adjacency import contacts, neighbour_offsets
from vgd_ros.core.decomposition.ellipsoids import (
    _fit,
    _inside_box_of,
)
from vgd_ros.core.types import DecompositionResult, Ellipsoid, GridGeometry, Joint, OccupancyGrid

__all__ = ["DecompositionParams", "decompose", "find_joints"]


@dataclass(frozen=True)
class DecompositionParams:
    """Every parameter of the Volume Geometric Decomposition.

    Lengths are in voxels (multiplied by the grid resolution where metres are needed), as the
    paper's are: a length of half a voxel is the discretisation at any resolution, while a count
    such as ``min_voxels`` names a volume that shrinks with the voxel (``config/vgd_fine.yaml``
    scales it by 8 for half the voxel edge).

    Attributes:
        connectivity: neighbourhood of the BFS searches (connected components, ellipsoid
            expansion) and of the joint contacts: 6, 18 or 26. Default 26. Paper silent: our
            choice because a 26-connected BFS keeps one-voxel-thin limbs joined to the body.
        min_voxels: minimum number of occupied voxels an ellipsoid must enclose to be accepted as
            a part (step d). Default 10; the paper's §6 uses 15. Our choice because on the
            default 64³ grid (3.1 cm voxels) a person's hands and feet hold 10-14 voxels, so at
            15 they can never be parts: on the fused grids of the five synthetic scenes 10 raises
            the coverage (dancer 0.95 -> 0.96, child_ball 0.90 -> 0.93) at the same ARI.
        max_rejections: consecutive rejected ellipsoids (step d) after which the rest of the
            current component is marked analyzed (100). Paper silent: its loop searches the
            component again after every rejection, which is quadratic on a large sparse
            component of noise (a random 20 % fill: 26 s at 48³); the synthetic scenes never
            reject more than 23 in a row, so their decompositions are unchanged.
        max_empty_ratio: largest accepted fraction of the grid cells inside an ellipsoid that are
            not occupied by any object; an expansion step that exceeds it ends the expansion and
            the last valid ellipsoid is kept (step c). Default 0.3 (paper §6).
        patience: expansion steps without growth after which the expansion stops (step c).
            Default 3. Paper silent ("a certain number of iterations"): our choice because once
            the BFS has exhausted the reachable voxels a step can still grow the ellipsoid only
            by moving its centre, which settles within a couple of steps.
        sigma_scale: semi-axis length of the covariance fit (step c.1) is
            ``sigma_scale * sqrt(eigenvalue)``, in voxels. Default sqrt(5) ≈ 2.236. Paper: "the
            eigenvalues correspond to the modules of these axes", which is dimensionally a
            variance; sqrt(5 λ) is the semi-axis of a uniform solid ellipsoid of variance λ. Used
            to decide which axes are too short (step c.2); the final lengths come from eq. (1).
        min_semi_axis: minimal semi-axis length, voxels (step c.2 threshold and lower bound of
            every final semi-axis). Default 0.5. Paper silent: our choice because 0.5 voxel is
            the inscribed radius of one voxel, so a one-voxel-thick layer is "short" across its
            thickness (its covariance there is 0) while a two-voxel layer (sqrt(5 · 0.25) ≈ 1.1)
            is not, and a lone voxel's ellipsoid contains exactly that voxel.
        extent_padding: added to each half extent of eq. (1), voxels. Default 0.5. Paper: the
            semi-axis is half the extent of the voxel *centres*; a voxel is a cube, so the solid
            reaches half a voxel further on each side, and without it a single voxel layer would
            have a zero semi-axis.
        mode_tie_break: which of several equally frequent coordinates is the per-axis mode of a
            component (step b): ``"lowest"``, ``"middle"`` (the median of the tied values,
            rounding down) or ``"highest"``. Default ``"middle"``. Paper silent: our choice
            because box-like components have flat histograms and the paper chose the mode to
            keep the seed away from the borders, which "lowest" would defeat.
        center: centre of the adjusted ellipsoid of eq. (1)-(2): ``"extent"`` (midpoint of the
            voxels' extent along each principal axis) or ``"mean"`` (the voxels' mean, step c.1).
            Default ``"mean"``. Paper silent: eq. (1) only changes the axes' lengths and keeps
            the ellipsoid of c.1, centred on the mean. Half-extent semi-axes around the mean leave
            the far side of an asymmetric voxel set outside the ellipsoid (those voxels stay free
            and seed again); an ellipsoid that has started into a limb is lopsided towards it,
            so the mean-centred refit lags behind the limb where the extent-centred one reaches
            further along it with every step. On the fused grids of the five synthetic scenes
            ``"mean"`` raises the mean ARI from 0.68 to 0.70 (``"extent"`` was chosen on the
            older, fatter grids).
        move_cuts: after the decomposition, move the boundary between every two touching
            ellipsoids to the narrowest cross-section between their centres, then refit both.
            Default True. Not in the paper: body joints sit at narrowings (neck, wrists,
            elbows, knees, crotch) while the greedy expansion stops wherever the empty ratio
            first exceeds ``max_empty_ratio``, e.g. with the tops of both thighs in the pelvis.
            The voxels of the pair within ``cut_radius_scale`` of the axis between the centres
            of their voxels are counted per slice one voxel thick; if the fewest lie in a slice
            with wider ones on both sides (see ``cut_min_depth``), the voxels of the tube on the
            first centre's side of it go to the first ellipsoid, on the other side to the
            second (the slice's own voxels stay as they were), unless either would keep fewer
            than ``min_voxels``. Pairs go in order of their ids, one pass, over the contacts of
            the decomposition. The search spans the whole segment between the centres: a
            window of 5 or 8 slices around the current cut gave mean ARI 0.648 / 0.656 against
            0.659 over the four human scenes. A refitted ellipsoid is the fit of step c to its
            voxels, scaled up until it encloses them all or up to the largest scale (bisection,
            1/64 of the range) that keeps its empty ratio within ``max_empty_ratio``, so that
            moved cuts keep the coverage; its empty ratio is that of the final shape and may
            exceed ``max_empty_ratio`` where the unscaled fit already does (3 % of the
            ellipsoids on the synthetic scenes). Measured on the fused grids of the five
            synthetic scenes (36 frames, every 4th): mean ARI 0.700 -> 0.726 (dancer 0.689 ->
            0.716, protocol 0.559 -> 0.623, child_ball 0.690 -> 0.696, dog_man 0.571 -> 0.603,
            balls unchanged), coverage up on every scene; on the frames in between (every 4th
            from the 3rd) 0.654 -> 0.684 over the four human scenes; every 6th (docs/quality.md's
            table) 0.704 -> 0.732. Costs a third more decomposition time on the demo's 64³
            dancer grids (4.3 -> 5.8 ms per frame; the numpy pair loop took 8.2).
        cut_radius_scale: radius of the tube around the axis between two centres in which
            ``move_cuts`` counts the voxels of a slice, times the middle semi-axis of the
            thinner of the two ellipsoids. Default 1.0. Our choice: about the thinner part's
            own radius, so that the count sees that part's cross-section and not a third limb
            beside it; 0.9 and 1.1 give mean ARI 0.716 and 0.722 on the scenes above, a fixed
            2.5-3 voxels about the same as 1.0.
        cut_min_depth: how much narrower the narrowest slice must be than the widest slice
            on either side of it (the smaller of the two maxima), as a fraction of that, for
            ``move_cuts`` to move a cut there. Default 0.1. Our choice: 0 also moves cuts to
            insignificant dips along a limb (mean ARI 0.717 on the scenes above),
            0.2 misses shallow narrowings (0.721).
        split_branches: after ``move_cuts``, slice every ellipsoid's voxels across each of its
            three axes, one voxel thick; where a slice falls apart into two or more 26-connected
            pieces of ``branch_min_voxels`` or more, every piece but the one the axis passes
            through (within one voxel) leaves the ellipsoid, all of them where the axis runs
            through none (in the gap between two thighs). Each branch taken off goes to the other
            ellipsoid its voxels touch most (see ``branch_enclosed_share``), else stays (see
            ``branch_new_ellipsoids``); the ellipsoids that changed are refitted as ``move_cuts``
            refits them, and one left without voxels is dropped. Default True. Not in the paper (an
            ellipsoid must not bridge two branches of the volume, which the empty ratio cannot see
            when the gap is narrow). Measured on the fused grids of five captures (every 3rd frame;
            "hard" = 320×240, 10 frames/s, one background frame, noise 5), with ``absorb_voxels``
            30: ARI dancer 0.725 -> 0.732, hard dancer 0.642 -> 0.649, protocol 0.679 -> 0.704,
            dog_man 0.596 -> 0.604, child_ball 0.723 -> 0.723, coverage the same or up to 0.003
            higher (with the defaults of ``branch_min_share`` and ``branch_enclosed_share``);
            ellipsoids holding ≥ 20 % of each of two unjoined true parts a frame: dancer 0.83 ->
            0.67, protocol 1.67 -> 1.33, hard dancer 0.60 -> 0.30. Slicing across the long axis
            alone gained half as much (a pelvis that took the tops of both thighs is widest across
            the body); slices 2 or 3 voxels thick 0.002-0.008 less; an axis radius of 0.5 or 2
            voxels moved the scenes both ways by up to 0.02. Costs 2-3 ms a frame on the demo's 64³
            dancer grids.
        branch_min_voxels: voxels a piece of a slice needs to count as a branch in
            ``split_branches`` (smaller pieces are specks of the surface). Default 3. On the 14
            captures of ``split_narrowings`` (with it and the two defaults below) 4 gave 0.003
            less mean ARI (the hard ``standing`` capture 0.625 -> 0.540: a forearm hanging by
            the hip is 3-6 voxels a slice at 320×240).
        branch_min_share: share of the largest piece of its slice that a piece must hold to
            count as a branch in ``split_branches``. Default 0 (any piece of
            ``branch_min_voxels``). Near its tips, where the surface runs almost along a slice, a
            lone solid ellipsoid's slices break into a main piece and rim pieces (24 of its 2525
            voxels at 0; none at 0.15-0.25 in five orientations), but a rim piece only moves
            where another ellipsoid touches it. On the 14 captures 0.25 gave 0.025 less mean ARI
            (forearms of 5 voxels a slice beside a torso of 50 were not branches: the standing
            ARI 0.628 -> 0.469), 0.1 0.010 less.
        branch_enclosed_share: the branches ``split_branches`` takes from one ellipsoid are
            not given to another where the receiver, refitted, encloses less than this share of
            them (its refit is held by ``max_empty_ratio``; voxels outside every ellipsoid lower
            the coverage). Default 0.5. On the 14 captures 0.8 gave 0.021 less mean ARI, 0
            0.005 more at the same mean coverage (0.963); kept at 0.5 for the frames where a
            receiver cannot hold its branch (one 160×120 dancer frame, 0.954 at 0.5 and 0,
            0.925-0.930 before ``split_narrowings``).
        branch_new_ellipsoids: a branch ``split_branches`` took off and no neighbour takes
            becomes an ellipsoid of its own, if it holds ``min_voxels`` and its fit keeps
            ``max_empty_ratio``. Default False. Per frame it helps (ARI standing 0.414 -> 0.441,
            protocol 0.704 -> 0.716, dog_man 0.604 -> 0.612, the others within 0.001), but the
            model over it scored lower (bench/quality_model.py: dancer 0.749 -> 0.739, protocol
            0.755 -> 0.712, dog_man 0.563 -> 0.556; voxel switches 28 / 54 / 28 -> 20 / 65 /
            32), and the model is what a tracker follows.
        split_narrowings: after ``split_branches``, cut every ellipsoid of at least twice
            ``narrowing_min_voxels`` voxels in two at its narrowest slice (one voxel thick)
            across its longest axis, where the ``narrowing_side_quantile`` of the slices on each
            side holds ``1 + narrowing_depth`` times its voxels or more and each half holds
            ``narrowing_min_voxels`` or more (the profile counts the voxels of slivers lying
            mostly inside the ellipsoid too); the cut stands if both halves, refitted, keep
            ``max_empty_ratio`` and enclose as many of their voxels as the whole did. Default
            True. Not in the paper: the growth of step c stops on
            the empty ratio, which a waist or a hip does not raise, so a torso and a pelvis
            standing upright (or a pelvis and a thigh) came out as one ellipsoid; body joints sit
            where the volume narrows, as ``move_cuts`` already assumes between two ellipsoids.
            Measured on the fused grids of 14 captures (every 3rd frame; the bench scenes, the
            ``standing`` scene and ``--hard`` ones at 10-20 frames/s, 320×240-480×360, noise
            5-8; docs/algorithms.md), with the branch defaults below: mean ARI 0.647 -> 0.678, no
            capture lower by more than 0.001 (standing 0.493 -> 0.628, hard standing 0.463 ->
            0.625, dog_man 0.601 -> 0.671).
        narrowing_depth: how much narrower (fraction) the cut slice of ``split_narrowings``
            must be than the slices on each side. Default 0.1 (0.05 the same mean ARI on the 14
            captures, 0.15 0.008 lower, 0.2 0.014 lower).
        narrowing_side_quantile: the quantile of each side's slices that ``split_narrowings``
            compares the cut slice with. Default 0.75. Our choice: a lone wide slice (a shoulder
            row holding the upper arms) is no side; with the widest slice (1.0) and depth 0.2
            the mean ARI was 0.673 and the hard standing capture 0.547 against 0.625; 0.5
            found half the waists (mean 0.660).
        narrowing_min_voxels: voxels each half of a ``split_narrowings`` cut must hold (and
            ``min_voxels`` at least). Default 20 (twice ``min_voxels``: a hand or a foot is not
            cut off its limb); 40 changed the mean ARI by under 0.001.
        absorb_voxels: after ``split_narrowings``, an ellipsoid of fewer voxels than this is merged
            into the touching ellipsoid whose union with it, refitted, is least empty, if that
            union keeps ``max_empty_ratio`` and encloses all of the small one's voxels (so the
            coverage stays); smallest first. 0 turns it off. Default 30 (3 × ``min_voxels``).
            Not in the paper: slivers at joints and on specks of the surface are parts of
            nothing. Measured on the scenes above: ellipsoids a frame for 15 true parts (dancer
            19.3 -> 16.9, hard dancer 24.3 -> 21.1, protocol 15.4 -> 13.6; dog_man 24.4 -> 21.6
            for 19, child_ball 11.6 -> 10.4 for 16), ARI 0.001-0.005 higher, coverage the same
            within 0.003. Without the enclosure test, 15 voxels already cost 0.003-0.013 of
            coverage (the merged ellipsoid left the sliver outside) and child_ball 0.008 ARI;
            50 changes the counts by under one ellipsoid more.
    """

    connectivity: int = 26
    min_voxels: int = 10
    max_rejections: int = 100
    max_empty_ratio: float = 0.3
    patience: int = 3
    sigma_scale: float = float(np.sqrt(5.0))
    min_semi_axis: float = 0.5
    extent_padding: float = 0.5
    mode_tie_break: Literal["lowest", "middle", "highest"] = "middle"
    center: Literal["extent", "mean"] = "mean"
    move_cuts: bool = True
    cut_radius_scale: float = 1.0
    cut_min_depth: float = 0.1
    split_branches: bool = True
    branch_min_voxels: int = 3
    branch_min_share: float = 0.0
    branch_enclosed_share: float = 0.5
    branch_new_ellipsoids: bool = False
    split_narrowings: bool = True
    narrowing_depth: float = 0.1
    narrowing_side_quantile: float = 0.75
    narrowing_min_voxels: int = 20
    absorb_voxels: int = 30

    def __post_init__(self) -> None:
        if self.connectivity not in (6, 18, 26):
            raise ValueError(f"connectivity must be 6, 18 or 26, got {self.connectivity!r}")
        if int(self.min_voxels) != self.min_voxels or self.min_voxels < 1:
            raise ValueError(f"min_voxels must be an integer >= 1, got {self.min_voxels!r}")
        if int(self.max_rejections) != self.max_rejections or self.max_rejections < 1:
            raise ValueError(
                f"max_rejections must be an integer >= 1, got {self.max_rejections!r}"
            )
        if not 0.0 <= self.max_empty_ratio <= 1.0:
            raise ValueError(f"max_empty_ratio must be in [0, 1], got {self.max_empty_ratio!r}")
        if int(self.patience) != self.patience or self.patience < 1:
            raise ValueError(f"patience must be an integer >= 1, got {self.patience!r}")
        # Finite as well: an infinite extent or semi-axis sizes the kernels' boxes by floor(inf).
        if not (math.isfinite(self.sigma_scale) and self.sigma_scale > 0):
            raise ValueError(f"sigma_scale must be finite and > 0, got {self.sigma_scale!r}")
        if not (math.isfinite(self.min_semi_axis) and 0 < self.min_semi_axis <= 100):
            raise ValueError(
                f"min_semi_axis must be in (0, 100] voxels, got {self.min_semi_axis!r}"
            )
        if not (math.isfinite(self.extent_padding) and 0 <= self.extent_padding <= 100):
            raise ValueError(
                f"extent_padding must be in [0, 100] voxels, got {self.extent_padding!r}"
            )
        if self.mode_tie_break not in ("lowest", "middle", "highest"):
            raise ValueError(
                "mode_tie_break must be 'lowest', 'middle' or 'highest', "
                f"got {self.mode_tie_break!r}"
            )
        if self.center not in ("extent", "mean"):
            raise ValueError(f"center must be 'extent' or 'mean', got {self.center!r}")
        if not (math.isfinite(self.cut_radius_scale) and self.cut_radius_scale > 0):
            raise ValueError(
                f"cut_radius_scale must be finite and > 0, got {self.cut_radius_scale!r}"
            )
        if int(self.branch_min_voxels) != self.branch_min_voxels or self.branch_min_voxels < 1:
            raise ValueError(
                f"branch_min_voxels must be an integer >= 1, got {self.branch_min_voxels!r}"
            )
        if not 0.0 <= self.branch_min_share <= 1.0:
            raise ValueError(f"branch_min_share must be in [0, 1], got {self.branch_min_share!r}")
        if not 0.0 <= self.branch_enclosed_share <= 1.0:
            raise ValueError(
                f"branch_enclosed_share must be in [0, 1], got {self.branch_enclosed_share!r}"
            )
        if not (math.isfinite(self.narrowing_depth) and self.narrowing_depth >= 0):
            raise ValueError(
                f"narrowing_depth must be finite and >= 0, got {self.narrowing_depth!r}"
            )
        if not 0.0 <= self.narrowing_side_quantile <= 1.0:
            raise ValueError(
                f"narrowing_side_quantile must be in [0, 1], got {self.narrowing_side_quantile!r}"
            )
        if int(self.narrowing_min_voxels) != self.narrowing_min_voxels or (
            self.narrowing_min_voxels < 1
        ):
            raise ValueError(
                f"narrowing_min_voxels must be an integer >= 1, got {self.narrowing_min_voxels!r}"
            )
        if int(self.absorb_voxels) != self.absorb_voxels or self.absorb_voxels < 0:
            raise ValueError(f"absorb_voxels must be an integer >= 0, got {self.absorb_voxels!r}")
        if not 0.0 <= self.cut_min_depth < 1.0:
            raise ValueError(f"cut_min_depth must be >= 0 and < 1, got {self.cut_min_depth!r}")


def find_joints(
    labels: np.ndarray,
    ellipsoids: tuple[Ellipsoid, ...],
    geometry: GridGeometry,
    connectivity: int = 26,
) -> tuple[Joint, ...]:
    """Joints between ellipsoids whose voxels are neighbours (Simas et al. 2013, §4).

    Args:
        labels: int array of shape ``geometry.shape``, ellipsoid id per voxel, -1 for none.
        ellipsoids: the ellipsoids the ids refer to (for the centres).
        geometry: the grid.
        connectivity: 6, 18 or 26 — which voxel pairs count as neighbours.

    Returns:
        One joint per pair of ellipsoids with at least one neighbouring voxel pair, sorted by
        ``(ellipsoid_a, ellipsoid_b)``; position = mean of the contact pairs' midpoints (metres),
        ``v1``/``v2`` = centres of a/b minus the position.

    References:
        Simas et al. 2013, §4 ("connection is established between ellipsoids that enclose
        neighbor voxels") and Figure 1b.
    """
    if connectivity not in (6, 18, 26):
        raise ValueError(f"connectivity must be 6, 18 or 26, got {connectivity!r}")
    labels = np.asarray(labels)
    if labels.shape != tuple(geometry.shape) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(
            f"labels must be integers of shape geometry.shape {tuple(geometry.shape)}, got "
            f"{labels.dtype} {labels.shape}"
        )
    if labels.size and labels.max() >= len(ellipsoids):
        raise ValueError(
            f"labels name ellipsoid {int(labels.max())}, but there are {len(ellipsoids)}"
        )
    assigned = labels >= 0
    if not assigned.any():
        return ()
    # Work on the bounding box of the labelled voxels, padded so neighbours stay in range.
    spans = [np.flatnonzero(assigned.any(axis=ax)) for ax in ((1, 2), (0, 2), (0, 1))]
    start = np.array([sp[0] for sp in spans])
    box = tuple(slice(sp[0], sp[-1] + 1) for sp in spans)
    lab = np.pad(labels[box], 1, constant_values=-1)
    flat = lab.reshape(-1)
    return _joints(
        flat, np.flatnonzero(flat >= 0), lab.shape, start - 1, ellipsoids, geometry, connectivity
    )


def _joints(
    flat_labels: np.ndarray,
    idx: np.ndarray,
    shape: tuple[int, ...],
    offset: np.ndarray,
    ellipsoids: tuple[Ellipsoid, ...],
    geometry: GridGeometry,
    connectivity: int,
) -> tuple[Joint, ...]:
    """:func:`find_joints` on C-order flat labels of an array of ``shape`` whose border is
    unlabelled; ``idx`` = flat indices of the labelled voxels, ``offset`` = grid index of the
    array's voxel (0, 0, 0)."""
    pairs, counts, midpoints = contacts(flat_labels, idx, shape, connectivity)
    if len(pairs) == 0:
        return ()
    # All joints at once: the same arithmetic per row as one at a time.
    positions = geometry.centers(midpoints + offset)
    centers = np.array([np.asarray(e.center, dtype=float) for e in ellipsoids])
    v1 = centers[pairs[:, 0]] - positions
    v2 = centers[pairs[:, 1]] - positions
    return tuple(
        Joint(
            id=j,
            ellipsoid_a=int(pairs[j, 0]),
            ellipsoid_b=int(pairs[j, 1]),
            position=positions[j],
            v1=v1[j],
            v2=v2[j],
            n_contacts=int(counts[j]),
        )
        for j in range(len(pairs))
    )


class _Decomposer:
    """State of one decomposition over the padded, C-order-flattened grid."""

    def __init__(self, occupied: np.ndarray, params: DecompositionParams) -> None:
        self.p = params
        # The ellipsoid of a lone voxel (step c.2 case 1, then eq. (1)), centred on the voxel.
        self.unit_fit = _fit(np.zeros((3, 1)), 1, np.zeros(3), np.zeros((3, 3)), params)
        lo, inside = _inside_box_of(*self.unit_fit)
        unit = np.argwhere(inside) + lo
        # Padding: one voxel for the neighbour offsets, and enough for the lone-voxel ellipsoid.
        self.pad = int(max(1, np.abs(unit).max()))
        # np.pad costs ten times this on the 64³ grids.
        occ = np.zeros(tuple(n + 2 * self.pad for n in occupied.shape), dtype=bool)
        occ[tuple(slice(self.pad, self.pad + n) for n in occupied.shape)] = occupied
        self.shape = occ.shape
        self.shape_arr = np.array(occ.shape, dtype=np.int64)
        strides = np.array([occ.shape[1] * occ.shape[2], occ.shape[2], 1], dtype=np.int64)
        self.offs = neighbour_offsets(params.connectivity) @ strides
        self.unit_cells = unit @ strides
        # Flat indices of the occupied voxels, raster order (the arrays are mostly empty).
        self.occupied_idx = np.flatnonzero(occ)
        # The arrays over the box are filled through these indices: np.where over the box
        # took 2 ms a frame on the 128³ dancer.
        self.state = np.full(occ.size, ellipsoid_kernels.EMPTY, dtype=np.uint8)
        self.state[self.occupied_idx] = ellipsoid_kernels.FREE
        self.comp_buffer = np.empty(len(self.occupied_idx), dtype=np.int64)
        self.obj = np.zeros(occ.size, dtype=np.int32)
        n_obj = ellipsoid_kernels.label_objects(
            self.state, self.occupied_idx, self.offs, self.obj, self.comp_buffer
        )
        # Step a's marks: NOT_FREE for the voxels that may not seed a component (empty,
        # assigned or analyzed), else the stamp of the last component search that visited it.
        self.seed_mark = np.full(occ.size, label_kernels.NOT_FREE, dtype=np.int32)
        self.seed_mark[self.occupied_idx] = 0
        # Free voxels left in each object: an object with fewer than min_voxels of them cannot
        # yield an accepted ellipsoid any more, so its components are marked analyzed at once
        # (the same outcome as rejecting their ellipsoids one by one, without the work).
        self.obj_free = np.bincount(self.obj[self.occupied_idx], minlength=n_obj + 1)
        self.labels = np.full(occ.size, -1, dtype=np.int32)
        self._labelled: tuple[np.ndarray, np.ndarray] | None = None
        # Visit stamps (an int stamp avoids clearing arrays between searches): of the voxels
        # gathered per expansion, and of the expansion's BFS, where voxels that are not free
        # carry label_kernels.NOT_FREE.
        self.work_idx = np.empty((5, len(self.occupied_idx)), dtype=np.int64)
        self.work_xyz = np.empty((3, len(self.occupied_idx)))
        self.in_v = np.zeros(occ.size, dtype=np.int32)
        self.bfs_mark = self.seed_mark.copy()  # the free voxels are the occupied ones
        self.counters = np.zeros(2, dtype=np.int64)  # [expansion stamp, BFS id]
        self.component_stamp = np.zeros(1, dtype=np.int64)  # of the last component search
        p = params
        # The arguments of every expansion but its seed (the arrays are updated in place).
        self.grow_args = (
            self.state,
            self.obj,
            self.bfs_mark,
            self.in_v,
            self.counters,
            self.offs,
            self.unit_cells,
            *self.unit_fit,
            self.shape_arr,
            self.work_idx,
            self.work_xyz,
            p.max_empty_ratio,
            p.patience,
            p.sigma_scale,
            p.min_semi_axis,
            p.extent_padding,
            p.center == "extent",
        )
        self.tie_break = {
            "lowest": label_kernels.TIE_LOWEST,
            "middle": label_kernels.TIE_MIDDLE,
            "highest": label_kernels.TIE_HIGHEST,
        }[params.mode_tie_break]

    def labelled(self) -> tuple[np.ndarray, np.ndarray]:
        """The labelled voxels once step d is done: their flat indices (ascending) and their
        (N, 3) coordinates (float). The passes after step d move voxels between ellipsoids but
        never label or unlabel one, so the set is found once for all of them (a scan of the
        box each)."""
        if self._labelled is None:
            idx = np.flatnonzero(self.labels >= 0)
            points = np.array(np.unravel_index(idx, self.shape), dtype=float).T
            self._labelled = (idx, np.ascontiguousarray(points))
        return self._labelled

    def _grow(self, seed: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...], float]:
        """Expand an ellipsoid from ``seed`` (step c). Returns the voxels it was fitted to and
        the free voxels it encloses (flat indices), its ``(center, directions, semi_axes)`` in
        padded voxel coordinates, and its empty ratio."""
        support, enclosed, center, dirs, semi, ratio = ellipsoid_kernels.grow(
            seed, *self.grow_args
        )
        return support, enclosed, (center, dirs, semi), ratio

    # -- the whole loop --------------------------------------------------------------------

    def run(self) -> list[tuple[int, tuple[np.ndarray, ...], int, float]]:
        """Decompose; returns ``(object, (center, directions, semi_axes), n_voxels,
        empty_ratio)`` per accepted ellipsoid (padded voxel coordinates) and fills
        ``self.labels``."""
        out = []
        position = 0
        rejected = 0
        # "The process is repeated until all voxels have been analyzed" (Algorithm 1).
        while True:
            # Steps a and b; the components of objects with fewer than min_voxels free voxels
            # are marked analyzed at once (the same outcome as rejecting their ellipsoids one
            # by one, without the work).
            position, n_component, seed = label_kernels.next_seed(
                self.seed_mark,
                self.occupied_idx,
                position,
                self.offs,
                self.component_stamp,
                self.comp_buffer,
                self.obj,
                self.obj_free,
                self.p.min_voxels,
                self.shape_arr,
                self.tie_break,
            )
            if n_component == 0:
                return out
            component = self.comp_buffer[:n_component]
            group = self.obj[seed]
            support, voxels, fit, ratio = self._grow(seed)
            # Step d: accepted if it encloses at least min_voxels occupied voxels, which become
            # assigned; otherwise they are only marked analyzed (they never seed again). The
            # ratio test matters for the seed's own lone-voxel shape, kept when the very first
            # expansion is invalid: with a min_semi_axis above half a voxel it spans
            # neighbours, and may be emptier than max_empty_ratio allows.
            if len(voxels) >= self.p.min_voxels and ratio <= self.p.max_empty_ratio:
                self.labels[voxels] = len(out)
                self.state[voxels] = ellipsoid_kernels.ASSIGNED
                self.bfs_mark[voxels] = label_kernels.NOT_FREE
                self.seed_mark[voxels] = label_kernels.NOT_FREE
                self.obj_free[group] -= len(voxels)
                out.append((int(group), fit, len(voxels), ratio))
                rejected = 0
            else:
                self.seed_mark[support] = label_kernels.NOT_FREE
                rejected += 1
                if rejected >= self.p.max_rejections:
                    # A sparse component (noise) where no ellipsoid is valid: the paper's loop
                    # would re-search all of it after every rejection, quadratic in its size.
                    self.seed_mark[component] = label_kernels.NOT_FREE
                    rejected = 0


def _occupied_box(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lowest and highest index (3,) each of the occupied voxels of a mask with at least
    one, from one scan in the mask's memory order (the pipeline's grids are Fortran-ordered)
    rather than a reduction over each pair of axes."""
    if occupied.flags.f_contiguous and not occupied.flags.c_contiguous:
        flat = np.flatnonzero(occupied.T)  # the C-order view of a Fortran-order mask
        ijk = np.array(np.unravel_index(flat, occupied.T.shape))[::-1]
    else:
        flat = np.flatnonzero(occupied)
        ijk = np.array(np.unravel_index(flat, occupied.shape))
    return ijk.min(axis=1), ijk.max(axis=1)


def decompose(
    grid: OccupancyGrid, params: DecompositionParams | None = None
) -> DecompositionResult:
    """Decompose the occupied voxels of a grid into ellipsoids and joints (VGD).

    Args:
        grid: occupancy grid; voxels with ``probability >= threshold`` are occupied.
        params: algorithm parameters (defaults: :class:`DecompositionParams`).

    Returns:
        The accepted ellipsoids (ids in order of acceptance; centres and axes in metres, world
        frame; ``group`` = index of the object, i.e. the connected component of the whole
        occupancy, numbered 0.. in the order of their first accepted ellipsoid; an object with
        none has no number), the joints between them and the
        (nx, ny, nz) int32 label array (ellipsoid id per voxel, -1 for none). Deterministic.

    Raises:
        ValueError: if the probability array is not 3-D or does not match the geometry.

    References:
        Simas et al. 2013, §5 (Algorithm 1, steps a-d) and §4 (joints); DESIGN §4.2.
    """
    params = DecompositionParams() if params is None else params
    geometry = grid.geometry
    prob = np.asarray(grid.probability)
    if prob.ndim != 3 or tuple(prob.shape) != tuple(geometry.shape):
        raise ValueError(
            f"grid.probability must have shape geometry.shape={tuple(geometry.shape)!r}, "
            f"got {prob.shape!r}"
        )
    occupied = grid.occupied
    labels = np.full(geometry.shape, -1, dtype=np.int32)
    if not occupied.any():
        return DecompositionResult(grid.stamp_ns, geometry, (), (), labels)
    # Work on the occupied bounding box only: cells outside it are empty, as are cells outside
    # the grid, so the result is the same and the cost follows the object, not the grid.
    lo, hi = _occupied_box(occupied)
    box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
    dec = _Decomposer(occupied[box], params)
    found = dec.run()
    if params.move_cuts:
        found = refine.move_cuts(dec, found)
    if params.split_branches:
        found = refine.split_branches(dec, found)
    if params.split_narrowings:
        found = refine.split_narrowings(dec, found)
    if params.absorb_voxels > 0:
        found = refine.absorb_slivers(dec, found)
    inner = tuple(slice(dec.pad, n - dec.pad) for n in dec.shape)
    labels[box] = dec.labels.reshape(dec.shape)[inner]
    res = float(geometry.resolution)
    groups: dict[int, int] = {}
    ellipsoids = []
    if found:  # the centres in one call, pad and crop undone
        centers = geometry.centers(np.array([fit[0] for _, fit, _, _ in found]) - dec.pad + lo)
    for eid, (obj, (_, dirs, semi), n_vox, ratio) in enumerate(found):
        ellipsoids.append(
            Ellipsoid(
                id=eid,
                center=centers[eid],
                axes=dirs * (semi * res)[:, None],
                n_voxels=n_vox,
                empty_ratio=ratio,
                group=groups.setdefault(obj, len(groups)),
            )
        )
    ell = tuple(ellipsoids)
    joints = _joints(
        dec.labels, dec.labelled()[0], dec.shape, lo - dec.pad, ell, geometry, params.connectivity
    )
    return DecompositionResult(
        stamp_ns=grid.stamp_ns, geometry=geometry, ellipsoids=ell, joints=joints, labels=labels
    )
