"""Voxel part labels refined by the parts' motion over the last frames.

The decomposition cuts the body anew in every frame, and where it cuts between two touching
parts moves from frame to frame by a few voxels. The Loose-Limbed model knows each part's rigid
pose in every frame, so a voxel of the current frame can be carried back by a part's motion to
where that part's material point was in an earlier frame: if the voxel belongs to the part, that
place was labelled with the part there too (Kakadiaris & Metaxas find parts the same way, as the
volumes that one rigid motion explains). A voxel next to a cut counts, for each part it touches,
the frames in which the part's motion carries it onto the part's own voxels, and takes the part
with the most such votes when that beats its current label's by a margin; the per-frame errors
of the cut then average out over the frames.

Works on voxel centres, not on a grid, so that the node can take them from a point cloud: the
voxels of a frame are keyed by their integer lattice coordinates relative to one of them, which
needs no grid origin (all centres of a grid lie on one lattice).

References:
    Kakadiaris, I. A., Metaxas, D. (1998). Three-dimensional human body model acquisition from
    multiple views. IJCV 30(3) (parts as the volumes of one rigid motion).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vgd_ros.core.model.loose_limbed import ModelState
from vgd_ros.core.types import LabelledVoxels

__all__ = [
    "MotionLabelParams",
    "MotionLabeller",
    "Pose",
    "part_voxels",
    "refine_part_voxels",
]

#: A part's pose: (3,) position of its body origin and (3, 3) body → world rotation.
Pose = tuple[np.ndarray, np.ndarray]

# Lattice coordinates are packed into one int64 key, 21 bits per axis (offset to be positive).
_AXIS_BITS = 21
_AXIS_OFFSET = 1 << (_AXIS_BITS - 1)


def part_voxels(
    ellipsoid_voxels: LabelledVoxels, ellipsoid_ids: Sequence[int], association: Sequence[int]
) -> LabelledVoxels:
    """The voxels relabelled from ellipsoid ids to the part id of each ellipsoid.

    Args:
        ellipsoid_voxels: voxels labelled with :attr:`Ellipsoid.id` (-1: in none).
        ellipsoid_ids: the frame's ellipsoid ids, in the order the model was given them.
        association: part id of each of those ellipsoids (:attr:`ModelState.association`).

    Raises:
        ValueError: a voxel names an ellipsoid that is not in ``ellipsoid_ids``, or the two
            sequences differ in length.
    """
    if len(ellipsoid_ids) != len(association):
        raise ValueError(
            f"association must have one entry per ellipsoid ({len(ellipsoid_ids)}), "
            f"got {len(association)}"
        )
    ids = np.asarray(ellipsoid_ids, dtype=np.int64)
    parts = np.asarray(association, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    labels = ellipsoid_voxels.labels
    inside = labels >= 0
    unknown = sorted(set(labels[inside].tolist()) - set(ids.tolist()))
    if unknown:
        raise ValueError(f"voxels name ellipsoids {unknown[:5]} that the frame does not have")
    out = np.full(labels.shape, -1, dtype=np.int64)
    if ids.size:
        out[inside] = parts[order][np.searchsorted(ids[order], labels[inside])]
    return LabelledVoxels(
        ellipsoid_voxels.stamp_ns, ellipsoid_voxels.points, out, ellipsoid_voxels.voxel_size
    )


@dataclass(frozen=True)
class MotionLabelParams:
    """Parameters of :class:`MotionLabeller`.

    Attributes:
        history_frames: earlier frames whose labels vote (3; 0: the labels pass through
            unchanged). Model ARI, mean over all frames, dancer / protocol / dog_man / balls
            (``bench/quality_model.py``): 0.750 / 0.673 / 0.605 / 1.000 against 0.727 / 0.649 /
            0.608 / 0.996 for the association's labels alone. Replayed on the recorded
            decompositions (voxels with a true part only): 1 frame 0.740 / 0.667 / 0.608, 3
            frames 0.749 / 0.674 / 0.605, 7 frames 0.753 / 0.679 / 0.603 at 1.3 times the
            cost (2-3 ms a frame at 64³ with 3).
        reach_voxels: a voxel may take a part that labels a voxel within this many steps of
            the 6-neighbourhood (1: only across the cut it lies on; 2: 0.750 / 0.672 / 0.599,
            twice the cost).
        min_vote_margin: votes a part needs above the voxel's current label to take it (1). A
            voxel in no ellipsoid (or in a tentative track, which has no pose) has 0 votes for
            its label. 2: 0.740 / 0.667 / 0.608.
    """

    history_frames: int = 3
    reach_voxels: int = 1
    min_vote_margin: int = 1

    def __post_init__(self) -> None:
        for name, low in (("history_frames", 0), ("reach_voxels", 1), ("min_vote_margin", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


@dataclass(frozen=True)
class _Frame:
    anchor: np.ndarray  # (3,) a voxel centre of the frame: the lattice's origin
    keys: np.ndarray  # (n,) sorted lattice keys of its voxels
    labels: np.ndarray  # (n,) part label of each, in key order
    poses: dict[int, Pose]


def _lattice(points: np.ndarray, anchor: np.ndarray, voxel_size: float) -> np.ndarray:
    """(n, 3) lattice coordinates of points relative to ``anchor``, rounded (float)."""
    return np.rint((points - anchor) / voxel_size)


def _keys(ijk: np.ndarray) -> np.ndarray:
    """The int64 key of each lattice coordinate; -1 for one that is not finite or is too far
    (2^20 voxels) from the anchor to pack (a diverged pose): it matches no voxel.

    NaN and huge coordinates cast to garbage, caught by the range test: callers silence the
    cast's warning once (``np.errstate(invalid="ignore")``) around their look-ups.
    """
    shifted = ijk.astype(np.int64) + _AXIS_OFFSET
    x, y, z = shifted[:, 0], shifted[:, 1], shifted[:, 2]
    # In range iff every axis is in [0, 2^21): no bit at or above bit 21 (negatives have all).
    ok = ((x | y | z) >> _AXIS_BITS) == 0
    return np.where(ok, (x << (2 * _AXIS_BITS)) | (y << _AXIS_BITS) | z, -1)


def _look_up(frame: _Frame, keys: np.ndarray) -> np.ndarray:
    """The label of the voxel of each key in ``frame`` (-1 where the frame has none; a key of
    -1 finds none, as a frame's own keys are all valid)."""
    if frame.keys.size == 0:
        return np.full(keys.shape, -1, dtype=np.int64)
    at = np.minimum(np.searchsorted(frame.keys, keys), frame.keys.size - 1)
    return np.where(frame.keys[at] == keys, frame.labels[at], -1)


def _offsets(reach: int) -> np.ndarray:
    """Lattice steps of L1 length 1 to ``reach`` (the 6-neighbourhood grown ``reach`` times)."""
    r = np.arange(-reach, reach + 1)
    steps = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    length = np.abs(steps).sum(axis=1)
    return steps[(length >= 1) & (length <= reach)]


class MotionLabeller:
    """Refines each frame's voxel labels with the parts' poses of the last frames.

    Feed it every frame in order with :meth:`update`; call :meth:`reset` when the sequence
    restarts. Deterministic: parts are visited in id order.
    """

    def __init__(self, params: MotionLabelParams | None = None) -> None:
        self.params = params if params is not None else MotionLabelParams()
        # The earlier frames and the current one, which votes for nothing.
        self._history: deque[_Frame] = deque(maxlen=self.params.history_frames + 1)
        self._voxel_size: float | None = None

    def reset(self) -> None:
        """Forget the earlier frames."""
        self._history.clear()
        self._voxel_size = None

    def update(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        poses: Mapping[int, Pose],
        voxel_size: float,
    ) -> np.ndarray:
        """Refine one frame's labels and remember the frame.

        Args:
            points: (n, 3) voxel centres of the frame (world, metres), on one lattice of
                spacing ``voxel_size`` (a grid's voxels, in any order).
            labels: (n,) part id of each voxel (the association's id of its ellipsoid), -1 for
                a voxel in no ellipsoid.
            poses: pose of each part of the model at this frame (the published parts).
            voxel_size: lattice spacing, metres; a change forgets the earlier frames.

        Returns:
            (n,) int64 refined labels: each voxel keeps its label unless a part it touches has
            ``min_vote_margin`` more votes (see the module docstring).
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        current = np.asarray(labels, dtype=np.int64).ravel()
        if current.shape != (len(pts),):
            raise ValueError(
                f"labels must have one entry per point ({len(pts)}), got shape {current.shape!r}"
            )
        if not (np.isfinite(voxel_size) and voxel_size > 0):
            raise ValueError(f"voxel_size must be a positive number, got {voxel_size!r}")
        if self._voxel_size != voxel_size:
            self.reset()
            self._voxel_size = float(voxel_size)
        if len(pts) == 0:
            self._remember(np.zeros(3), np.zeros(0, np.int64), current, poses)
            return current.copy()
        anchor = pts[0].copy()
        ijk = _lattice(pts, anchor, voxel_size)
        with np.errstate(invalid="ignore"):
            keys = _keys(ijk)
        if np.any(keys < 0):
            raise ValueError(
                f"points must be finite and within {_AXIS_OFFSET} voxels of each other, got a "
                f"range of {np.nanmin(pts, axis=0).tolist()} to {np.nanmax(pts, axis=0).tolist()}"
            )
        frame = self._remember(anchor, keys, current, poses)
        if self.params.history_frames == 0 or len(self._history) < 2:
            return current.copy()
        with np.errstate(invalid="ignore"):
            return self._vote(pts, ijk, current, frame)

    def _remember(
        self,
        anchor: np.ndarray,
        keys: np.ndarray,
        labels: np.ndarray,
        poses: Mapping[int, Pose],
    ) -> _Frame:
        order = np.argsort(keys, kind="stable")
        frame = _Frame(
            anchor=anchor,
            keys=keys[order],
            labels=labels[order],
            poses={
                int(pid): (np.asarray(c, dtype=float), np.asarray(r, dtype=float))
                for pid, (c, r) in poses.items()
            },
        )
        self._history.append(frame)
        return frame

    def _vote(
        self, pts: np.ndarray, ijk: np.ndarray, current: np.ndarray, frame: _Frame
    ) -> np.ndarray:
        p = self.params
        size = self._voxel_size
        assert size is not None
        earlier = list(self._history)[:-1]
        # The labels each voxel touches: its own and its neighbours' within reach.
        touched = np.stack(
            [_look_up(frame, _keys(ijk + step)) for step in _offsets(p.reach_voxels)], axis=1
        )
        # Only a voxel touching another label can change: the others keep theirs unvoted (a
        # third of the cost of voting everywhere, the same labels).
        cut = np.flatnonzero(np.any((touched >= 0) & (touched != current[:, None]), axis=1))
        touched = np.concatenate([current[cut, None], touched[cut]], axis=1)
        at_cut = current[cut]
        current_votes = np.zeros(cut.size, dtype=np.int64)
        best_votes = np.full(cut.size, -1, dtype=np.int64)
        best = at_cut.copy()
        for pid in sorted(frame.poses):
            rows = np.flatnonzero(np.any(touched == pid, axis=1))
            if rows.size == 0:
                continue
            position, rotation = frame.poses[pid]
            body = (pts[cut[rows]] - position) @ rotation
            votes = np.zeros(rows.size, dtype=np.int64)
            for past in earlier:
                if pid not in past.poses:
                    continue
                past_position, past_rotation = past.poses[pid]
                world = body @ past_rotation.T + past_position
                votes += _look_up(past, _keys(_lattice(world, past.anchor, size))) == pid
            own = at_cut[rows] == pid
            current_votes[rows[own]] = votes[own]
            # Strictly more: of equal counts the lower part id stays.
            better = (~own) & (votes > best_votes[rows])
            best[rows[better]] = pid
            best_votes[rows[better]] = votes[better]
        take = best_votes >= current_votes + p.min_vote_margin
        refined = current.copy()
        refined[cut[take]] = best[take]
        return refined


def refine_part_voxels(
    labeller: MotionLabeller,
    voxels: LabelledVoxels,
    ellipsoid_ids: Sequence[int],
    state: ModelState,
) -> LabelledVoxels:
    """The voxels' part labels, refined by the parts' motion.

    Args:
        labeller: the sequence's labeller (it remembers the earlier frames).
        voxels: the frame's voxels labelled with ellipsoid ids.
        ellipsoid_ids: the ids of the ellipsoids the model was given, in that order.
        state: the model after the frame (association and part poses).
    """
    parts = part_voxels(voxels, ellipsoid_ids, state.association)
    poses = {p.id: (p.position, p.rotation) for p in state.parts}
    labels = labeller.update(parts.points, parts.labels, poses, parts.voxel_size)
    return LabelledVoxels(parts.stamp_ns, parts.points, labels, parts.voxel_size)
