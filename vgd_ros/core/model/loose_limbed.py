"""The Loose-Limbed model of the objects in view, which explains each frame's voxels (DESIGN §4.3).

The model is a graph whose nodes are *parts* (solid ellipsoids with a pose and a velocity) and
whose edges are *connections* (joints: a point fixed in both parts' frames, and the relative
pose as a Gaussian pairwise potential, after Sigal et al. 2003). It is not rebuilt from each
frame's decomposition: once it has parts, every frame starts from them, as body-model trackers
do (Mikić et al. 2003, Caillette et al. 2008, and Kakadiaris & Metaxas' model-based tracking).
One :meth:`LooseLimbedModel.update` per frame runs:

1. **Predict** every part's centre with its velocity (the orientation as it was).
2. **E/M** (:mod:`~vgd_ros.core.model.fitting`), ``em_iterations`` times: every occupied voxel
   goes to the part under whose predicted ellipsoid it is most likely (or to the outlier class);
   every part's pose is refitted to its voxels by moments; the centres are then solved jointly
   with the connections' joint-coincidence constraints. Part ids persist by construction, and
   the cuts between parts stay where the parts' shapes put them.
3. **Detect**: an ellipsoid of the frame's decomposition whose voxels the model mostly leaves
   unexplained re-initializes a confirmed part that lost its data nearby (a limb that moved
   off its prediction keeps its id), or else starts a new, tentative part (a new object, a
   part coming into view or moving away from the part that held it); on the first frame every
   ellipsoid does. A model that leaves most of the frame unexplained has lost its data and
   restarts from the decomposition.
4. **Motion reveals parts** (Kakadiaris & Metaxas' criteria, carried into 3D): a part that the
   decomposition keeps cutting in two or more pieces at one place along it (in ``split_frames``
   of the last ``vote_window`` frames, within ``split_cut_spread``, as a leg once the knee
   bends) is split where it cuts it, and the pair is *articulated*: it is never merged again,
   so the leg stays two parts when it straightens.
   Two touching parts that keep one relative pose over ``merge_window`` frames, whose union is
   one ellipsoid, are merged (the larger keeps its id).
5. **Connections** from the contacts of the model's own voxel labels
   (:mod:`~vgd_ros.core.model.contacts`): the joint centre is the point fixed in both parts'
   frames (least squares over frames, Kakadiaris & Metaxas §4); a connection is published only
   while its parts touch, after ``confirm_frames`` frames of contact, reduced to the maximum
   spanning forest over the frames of contact (Chow & Liu 1968).

The per-frame decomposition keeps its role as the detector and initializer, and is published as
it is; a tracker follows the model's part ids, each of which lists the frame's ellipsoids it
explains.

References:
    Sigal, L., Isard, M., Sigelman, B. H., Black, M. J. (2003). Attractive people: Assembling
    loose-limbed models using non-parametric belief propagation. NIPS 2003.
    Kakadiaris, I. A., Metaxas, D. (1998). Three-dimensional human body model acquisition from
    multiple views. IJCV 30(3), pp. 191–218 (§3.3–3.5 part decomposition, §4 rotation centres).
    Mikić, I., Trivedi, M., Hunter, E., Cosman, P. (2003). Human body model acquisition and
    tracking using voxel data. IJCV 53(3), pp. 199–223.
    Caillette, F., Galata, A., Howard, T. (2008). Real-time 3-D human body tracking using learnt
    models of behaviour. CVIU 109(2), pp. 112–125.
    Chow, C. K., Liu, C. N. (1968). Approximating discrete probability distributions with
    dependence trees. IEEE Trans. Information Theory 14(3), pp. 462–467.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vgd_ros.core.model.contacts import count_pairs, label_contacts, objects, spanning_forest
from vgd_ros.core.model.fitting import assign_voxels, constrain_centres, fit_moments
from vgd_ros.core.model.geometry import exp_so3_batch, log_so3_batch
from vgd_ros.core.model.params import LooseLimbedParams
from vgd_ros.core.model.state import ConnectionState, ModelState, PartState
from vgd_ros.core.types import Ellipsoid, LabelledVoxels

__all__ = ["LooseLimbedModel"]


@dataclass
class _Part:
    """A part's track: pose, shape and velocity in its own body axes (not sorted by length)."""

    id: int
    centre: np.ndarray
    rotation: np.ndarray
    semi_axes: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    confirmed: bool = False
    hits: int = 1
    missing: int = 0
    voxels: int = 0
    #: Per recent frame: where along its long axis (metres from its centre, between its two
    #: largest pieces) the frame's decomposition cut the part; NaN where it did not.
    cut_votes: deque = field(default_factory=deque)
    #: This frame's semi-axes fitted to the part's voxels; None when it had too few.
    observed_axes: np.ndarray | None = None


@dataclass
class _Connection:
    """Evidence about a joint between two parts, in their body axes."""

    normal: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    rhs: np.ndarray = field(default_factory=lambda: np.zeros(6))
    joint_in_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    joint_in_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    created: int = 0
    support: int = 0
    last_contact: int = 0
    articulated: bool = False
    #: (relative translation in a's axes, relative rotation R_a^T R_b) per frame of contact.
    window: deque = field(default_factory=deque)
    #: Per recent frame of contact: did one of the frame's ellipsoids hold most of both parts?
    join_votes: deque = field(default_factory=deque)


class LooseLimbedModel:
    """The model over a sequence: one :meth:`update` per frame, in stamp order."""

    def __init__(self, params: LooseLimbedParams | None = None) -> None:
        self.params = params or LooseLimbedParams()
        self._parts: dict[int, _Part] = {}
        self._connections: dict[tuple[int, int], _Connection] = {}
        self._next_id = 0
        self._frame = 0
        self._stamp_ns: int | None = None

    def update(
        self, stamp_ns: int, ellipsoids: Sequence[Ellipsoid], voxels: LabelledVoxels
    ) -> ModelState:
        """Explain one frame's occupied voxels and refine the model.

        Args:
            stamp_ns: capture stamp, nanoseconds.
            ellipsoids: the frame's decomposition (the detector's candidates).
            voxels: the frame's occupied voxels, labelled with the ids of ``ellipsoids`` (-1:
                in none).
        """
        p = self.params
        if self._stamp_ns is not None and stamp_ns <= self._stamp_ns:
            raise ValueError(
                f"frame stamp {stamp_ns} is not later than the previous frame's {self._stamp_ns}"
            )
        ids = [int(e.id) for e in ellipsoids]
        if len(set(ids)) != len(ids):
            raise ValueError(f"ellipsoid ids must be unique, got {sorted(ids)}")
        unknown = set(np.unique(voxels.labels[voxels.labels >= 0]).tolist()) - set(ids)
        if unknown:
            raise ValueError(
                f"voxels name ellipsoids {sorted(unknown)[:5]} the frame does not have"
            )
        dt = self._gap_s(stamp_ns)
        self._frame += 1
        self._stamp_ns = stamp_ns
        points, size = voxels.points, voxels.voxel_size
        before = {pid: part.centre.copy() for pid, part in self._parts.items()}
        for part in self._parts.values():
            part.centre = part.centre + part.velocity * dt
        index = self._fit(points, size, p.em_iterations)
        if self._parts and len(index) and np.mean(index < 0) > p.reinit_unexplained:
            self._parts.clear()
            self._connections.clear()
            index = np.full(len(points), -1, dtype=np.int64)
        if self._detect(points, size, index, ellipsoids, voxels.labels):
            index = self._fit(points, size, 1)
        order = np.asarray(sorted(self._parts), dtype=np.int64)
        labels = order[index] if len(order) else index.copy()
        labels[index < 0] = -1
        self._settle(labels, before, dt, size)
        labels = np.where(np.isin(labels, list(self._parts)), labels, -1)
        overlap = _Overlap(labels, voxels.labels)
        contacts = label_contacts(points, labels, size)
        self._update_connections(contacts.as_dict(), overlap)
        self._vote_cuts(points, labels, voxels.labels, overlap)
        settled = labels
        labels = self._restructure(points, size, labels.copy(), voxels.labels, overlap)
        if not np.array_equal(labels, settled):
            contacts = label_contacts(points, labels, size)
            overlap = _Overlap(labels, voxels.labels)
        return self._state(stamp_ns, ellipsoids, voxels, labels, contacts.pairs, overlap)

    # -- per-frame fit -----------------------------------------------------------------------

    def _gap_s(self, stamp_ns: int) -> float:
        if self._stamp_ns is None:
            return 0.0
        gap = (stamp_ns - self._stamp_ns) * 1e-9
        return gap if 0 < gap <= self.params.max_gap_s else 0.0

    def _fit(self, points: np.ndarray, size: float, iterations: int) -> np.ndarray:
        """E/M rounds; returns each voxel's index into the sorted part ids (-1: outlier)."""
        p = self.params
        order = sorted(self._parts)
        parts = [self._parts[pid] for pid in order]
        index = np.full(len(points), -1, dtype=np.int64)
        if not parts:
            return index
        floor = p.min_semi_axis_voxels * size
        for round_ in range(iterations):
            centres = np.array([part.centre for part in parts])
            rotations = np.array([part.rotation for part in parts])
            semi_axes = np.maximum(np.array([part.semi_axes for part in parts]), floor)
            previous = index
            index, _ = assign_voxels(
                points, centres, rotations, semi_axes, outlier_radius=p.outlier_radius
            )
            if round_ == 0 and iterations > 1:
                self._recover(points, index, centres, rotations, semi_axes, size)
            if np.array_equal(index, previous):
                break  # converged: no voxel changed part, the fits would not move
            fit = fit_moments(points, index, rotations, size, observable_gap=p.observable_gap)
            seen = fit.count >= p.min_fit_voxels
            turn = log_so3_batch(np.einsum("kij,klj->kil", fit.rotation, rotations))
            turned = exp_so3_batch(p.rotation_rate * turn) @ rotations
            for k, part in enumerate(parts):
                part.voxels = int(fit.count[k])
                part.observed_axes = fit.semi_axes[k] if seen[k] else None
                if seen[k]:
                    part.centre, part.rotation = fit.centre[k], turned[k]
            counts = fit.count
            self._constrain(parts, order, counts)
        return index

    def _recover(
        self,
        points: np.ndarray,
        index: np.ndarray,
        centres: np.ndarray,
        rotations: np.ndarray,
        semi_axes: np.ndarray,
        size: float,
    ) -> None:
        """Against the prediction, a part left with almost none of the voxels its ellipsoid
        holds (a limb that moved or turned off its prediction) claims the unexplained voxels
        out to ``predicted_outlier_radius``, in ``index`` (in place)."""
        p = self.params
        expected = _expected_voxels(semi_axes, size)
        counts = np.bincount(index[index >= 0], minlength=len(centres))
        lost = np.flatnonzero(counts < p.lost_share * expected)
        free = np.flatnonzero(index < 0)
        if not len(lost) or not len(free):
            return
        near, _ = assign_voxels(
            points[free],
            centres[lost],
            rotations[lost],
            semi_axes[lost],
            outlier_radius=p.predicted_outlier_radius,
        )
        index[free[near >= 0]] = lost[near[near >= 0]]

    def _constrain(self, parts: list[_Part], order: list[int], counts: np.ndarray) -> None:
        """The centres solved with the joints of the connections in contact."""
        at = {pid: k for k, pid in enumerate(order)}
        edges = []
        for (a, b), conn in self._connections.items():
            if conn.support >= self.params.confirm_frames and conn.last_contact >= self._frame - 1:
                pa, pb = self._parts[a], self._parts[b]
                offset = pa.rotation @ conn.joint_in_a - pb.rotation @ conn.joint_in_b
                edges.append((at[a], at[b], offset))
        centres = np.array([part.centre for part in parts])
        solved = constrain_centres(centres, counts.astype(float), edges, self.params.joint_weight)
        for part, centre in zip(parts, solved):
            part.centre = centre

    def _detect(
        self,
        points: np.ndarray,
        size: float,
        index: np.ndarray,
        ellipsoids: Sequence[Ellipsoid],
        ellipsoid_labels: np.ndarray,
    ) -> bool:
        """The frame's ellipsoids the model leaves unexplained: each re-initializes a confirmed
        part that lost its data near it (``reacquire_distance``), or starts a new, tentative
        one."""
        p = self.params
        unexplained = index < 0
        lost = self._lost_parts(index, size)
        created = False
        for e in sorted(ellipsoids, key=lambda e: e.id):
            member = ellipsoid_labels == e.id
            free = member & unexplained
            n_free = int(free.sum())
            if n_free < p.new_part_voxels or n_free < p.new_part_share * int(member.sum()):
                continue
            centre, rotation, semi_axes, _ = _fit_one(points[free], e.rotation, size, p)
            unexplained &= ~free
            created = True
            owner = self._reacquiring(centre, n_free, lost)
            if owner is not None:
                # The part keeps its id and its learnt shape; its pose starts over from the
                # detection, its velocity from rest (the prediction was what failed).
                part = self._parts[owner]
                self._reshape(owner, (centre, rotation, part.semi_axes))
                part.velocity = np.zeros(3)
                del lost[owner]
                continue
            self._parts[self._next_id] = _Part(
                self._next_id, centre, rotation, semi_axes, observed_axes=semi_axes
            )
            self._next_id += 1
        return created

    def _lost_parts(self, index: np.ndarray, size: float) -> dict[int, float]:
        """The confirmed parts holding under ``lost_share`` of the voxels their ellipsoids
        hold, with that expected count."""
        p = self.params
        order = sorted(self._parts)
        if not order:
            return {}
        counts = np.bincount(index[index >= 0], minlength=len(order))
        semi = np.array([self._parts[pid].semi_axes for pid in order])
        expected = _expected_voxels(np.maximum(semi, p.min_semi_axis_voxels * size), size)
        return {
            pid: float(expected[k])
            for k, pid in enumerate(order)
            if self._parts[pid].confirmed and counts[k] < p.lost_share * expected[k]
        }

    def _reacquiring(self, centre: np.ndarray, voxels: int, lost: dict[int, float]) -> int | None:
        """The lost part nearest a detection at ``centre`` of ``voxels`` voxels, if that lies
        within ``reacquire_distance`` of the part's longest semi-axes and holds ``lost_share``
        of its expected voxels or more."""
        p = self.params
        best, nearest = None, np.inf
        for pid, expected in lost.items():
            if voxels < p.lost_share * expected:
                continue
            part = self._parts[pid]
            distance = float(np.linalg.norm(centre - part.centre)) / float(part.semi_axes.max())
            if distance <= p.reacquire_distance and distance < nearest:
                best, nearest = pid, distance
        return best

    def _settle(
        self,
        labels: np.ndarray,
        before: dict[int, np.ndarray],
        dt: float,
        size: float,
    ) -> None:
        """Shapes, velocities, seen / missing counts and confirmation after the fit."""
        p = self.params
        counts = dict(zip(*np.unique(labels[labels >= 0], return_counts=True)))
        for pid in sorted(self._parts):
            part = self._parts[pid]
            part.voxels = int(counts.get(pid, 0))
            if pid not in before:
                continue  # born this frame: its shape and pose are its first fit
            if part.observed_axes is None or part.voxels < p.min_fit_voxels:
                part.missing += 1
                if not part.confirmed or part.missing > p.max_missing:
                    self._remove(pid)
                continue
            part.missing = 0
            part.hits += 1
            rate = max(p.shape_rate, 1.0 / part.hits) if part.confirmed else 1.0 / part.hits
            part.semi_axes = (1 - rate) * part.semi_axes + rate * part.observed_axes
            if part.hits >= p.confirm_frames:
                part.confirmed = True
            if dt > 0:
                centre = before[pid]
                part.velocity = (1 - p.velocity_rate) * part.velocity + p.velocity_rate * (
                    part.centre - centre
                ) / dt

    def _remove(self, pid: int) -> None:
        del self._parts[pid]
        for key in [k for k in self._connections if pid in k]:
            del self._connections[key]

    # -- structure ---------------------------------------------------------------------------

    def _vote_cuts(
        self,
        points: np.ndarray,
        labels: np.ndarray,
        ellipsoid_labels: np.ndarray,
        overlap: _Overlap,
    ) -> None:
        """Each part's vote of this frame: does the decomposition cut it in two or more, and
        where along the part's long axis (between its two largest pieces; NaN: no cut)?"""
        p = self.params
        for pid, part in self._parts.items():
            pieces = self._pieces(pid, overlap)
            where = np.nan
            if len(pieces) >= 2:
                mine = labels == pid
                centres = [points[mine & (ellipsoid_labels == e)].mean(axis=0) for e in pieces[:2]]
                axis = part.rotation[:, int(np.argmax(part.semi_axes))]
                where = float((0.5 * (centres[0] + centres[1]) - part.centre) @ axis)
            part.cut_votes.append(where)
            while len(part.cut_votes) > p.vote_window:
                part.cut_votes.popleft()

    def _pieces(self, pid: int, overlap: _Overlap) -> list[int]:
        """The frame's ellipsoids that hold a piece of the part (largest first)."""
        p = self.params
        least = max(p.split_piece_voxels, p.split_piece_share * overlap.part_size(pid))
        return [e for e, n in overlap.of_part(pid) if n >= least]

    def _restructure(
        self,
        points: np.ndarray,
        size: float,
        labels: np.ndarray,
        ellipsoid_labels: np.ndarray,
        overlap: _Overlap,
    ) -> np.ndarray:
        """Splits and merges on the evidence of the recent frames; returns the voxels' part
        labels after them."""
        p = self.params
        for pid in sorted(self._parts):
            part = self._parts[pid]
            cuts = np.array([c for c in part.cut_votes if not np.isnan(c)])
            if (
                part.confirmed
                and len(cuts) >= p.split_frames
                and float(np.ptp(cuts)) <= p.split_cut_spread * size
            ):
                pieces = self._pieces(pid, overlap)
                if len(pieces) >= 2:
                    labels = self._split(pid, pieces, points, size, labels, ellipsoid_labels)
        merged: set[int] = set()
        for key in sorted(self._connections):
            conn = self._connections.get(key)
            if conn is None or merged & set(key) or not self._mergeable(key, conn, size):
                continue
            a, b = key
            keep, gone = (a, b) if self._parts[a].voxels >= self._parts[b].voxels else (b, a)
            union = (labels == a) | (labels == b)
            body = _fit_one(points[union], self._parts[keep].rotation, size, p)
            if body[3] < p.merge_fill:
                continue
            self._reshape(keep, body)
            self._parts[keep].voxels += self._parts[gone].voxels
            self._hand_over(gone, keep)
            self._remove(gone)
            labels[labels == gone] = keep
            merged.update(key)
        return labels

    def _mergeable(self, key: tuple[int, int], conn: _Connection, size: float) -> bool:
        """Two confirmed parts that the decomposition keeps holding in one ellipsoid, and that
        keep their distance (one rigid body), unless a split made them."""
        p = self.params
        a, b = (self._parts[k] for k in key)
        if conn.articulated or not (a.confirmed and b.confirmed):
            return False
        if sum(conn.join_votes) < p.merge_frames or len(conn.window) < p.vote_window:
            return False
        distances = np.linalg.norm([t for t, _ in conn.window], axis=1)
        return float(np.ptp(distances)) <= p.merge_translation_voxels * size

    def _split(
        self,
        pid: int,
        pieces: list[int],
        points: np.ndarray,
        size: float,
        labels: np.ndarray,
        ellipsoid_labels: np.ndarray,
    ) -> np.ndarray:
        """Split a part where the frame's decomposition cuts it (into ``pieces``, ellipsoid
        ids, largest first): the largest keeps the part's id."""
        p = self.params
        part = self._parts[pid]
        mine = np.flatnonzero(labels == pid)
        cut = ellipsoid_labels[mine]
        piece_index = np.full(len(mine), -1)
        for k, e in enumerate(pieces):
            piece_index[cut == e] = k
        fits = fit_moments(
            points[mine],
            piece_index,
            np.repeat(part.rotation[None], len(pieces), axis=0),
            size,
            observable_gap=p.observable_gap,
        )
        # Voxels in none of the pieces go to the piece they are nearest inside.
        nearest, _ = assign_voxels(
            points[mine],
            fits.centre,
            fits.rotation,
            np.maximum(fits.semi_axes, p.min_semi_axis_voxels * size),
            outlier_radius=np.inf,
        )
        piece_of = np.where(piece_index >= 0, piece_index, nearest)
        self._reshape(pid, (fits.centre[0], fits.rotation[0], fits.semi_axes[0]))
        part.voxels = int(np.sum(piece_of == 0))
        part.cut_votes.clear()
        for k in range(1, len(pieces)):
            new = _Part(
                self._next_id,
                fits.centre[k],
                fits.rotation[k],
                fits.semi_axes[k],
                confirmed=True,
                hits=part.hits,
                voxels=int(np.sum(piece_of == k)),
                velocity=part.velocity.copy(),
            )
            self._parts[new.id] = new
            labels[mine[piece_of == k]] = new.id
            key = (pid, new.id)
            # The pieces touched over the whole vote window: published at once, never merged.
            self._connections[key] = _Connection(
                created=self._frame,
                last_contact=self._frame,
                support=p.confirm_frames,
                articulated=True,
            )
            self._next_id += 1
        return labels

    def _hand_over(self, gone: int, keep: int) -> None:
        """A merged part's connections pass to the part it joined (their evidence restarts,
        their support stays), so the published tree keeps its edges through the merge."""
        for key in [k for k in self._connections if gone in k]:
            other = key[0] if key[1] == gone else key[1]
            conn = self._connections.pop(key)
            if other == keep:
                continue
            new_key = (min(keep, other), max(keep, other))
            if new_key not in self._connections:
                conn.normal[:], conn.rhs[:] = 0.0, 0.0
                conn.window.clear()
                conn.join_votes.clear()
                self._connections[new_key] = conn

    def _reshape(self, pid: int, body: tuple) -> None:
        """A part given a new body ``(centre, rotation, semi_axes, ...)`` (split or merge): its
        connections' evidence starts over."""
        part = self._parts[pid]
        part.centre, part.rotation, part.semi_axes = body[0], body[1], body[2]
        for key, conn in self._connections.items():
            if pid in key:
                conn.normal[:], conn.rhs[:] = 0.0, 0.0
                conn.window.clear()
                conn.join_votes.clear()

    def _update_connections(
        self, contacts: dict[tuple[int, int], np.ndarray], overlap: _Overlap
    ) -> None:
        p = self.params
        # Joint centre: min Σ_t γ^(T-t) |c_a + R_a j_a - c_b - R_b j_b|² over (j_a, j_b), with a
        # pull (joint_prior_weight) to the contact point in each body frame; the normal
        # equations of all connections in contact are solved in one batch.
        identity = (1.0 + p.joint_prior_weight) * np.eye(3)
        touched = []
        for key, point in contacts.items():
            conn = self._connections.setdefault(key, _Connection(created=self._frame))
            a, b = self._parts[key[0]], self._parts[key[1]]
            conn.support += 1
            conn.last_contact = self._frame
            rab = a.rotation.T @ b.rotation
            y = b.centre - a.centre
            normal = p.joint_forgetting * conn.normal
            normal[:3, :3] += identity
            normal[3:, 3:] += identity
            normal[:3, 3:] -= rab
            normal[3:, :3] -= rab.T
            conn.normal = normal
            conn.rhs = p.joint_forgetting * conn.rhs
            conn.rhs[:3] += a.rotation.T @ (y + p.joint_prior_weight * (point - a.centre))
            conn.rhs[3:] += b.rotation.T @ (p.joint_prior_weight * (point - b.centre) - y)
            touched.append(conn)
            conn.window.append((a.rotation.T @ y, rab))
            conn.join_votes.append(overlap.joined(key[0], key[1], p.merge_share))
            for window in (conn.window, conn.join_votes):
                while len(window) > p.vote_window:
                    window.popleft()
        if touched:
            solutions = np.linalg.solve(
                np.array([conn.normal for conn in touched]),
                np.array([conn.rhs for conn in touched])[:, :, None],
            )[:, :, 0]
            for conn, solution in zip(touched, solutions):
                conn.joint_in_a, conn.joint_in_b = solution[:3], solution[3:]
        for key in [
            k
            for k, c in self._connections.items()
            if self._frame - c.last_contact >= p.contact_window
        ]:
            del self._connections[key]

    # -- published state ---------------------------------------------------------------------

    def _state(
        self,
        stamp_ns: int,
        ellipsoids: Sequence[Ellipsoid],
        voxels: LabelledVoxels,
        labels: np.ndarray,
        contact_pairs: np.ndarray,
        overlap: _Overlap,
    ) -> ModelState:
        p = self.params
        association = [overlap.holder(int(e.id)) for e in ellipsoids]
        explains: dict[int, list[int]] = {}
        for e, pid in zip(ellipsoids, association):
            explains.setdefault(pid, []).append(int(e.id))
        published = [
            pid for pid in sorted(self._parts) if self._parts[pid].missing <= p.published_missing
        ]
        group = objects(published, contact_pairs)
        frames = {pid: _published_axes(self._parts[pid]) for pid in published}
        parts = tuple(
            self._part_state(
                pid, group[pid], frames[pid], tuple(explains.get(pid, ())), voxels.voxel_size
            )
            for pid in published
        )
        connections = self._connection_states(
            self._published_tree(set(published)), frames, voxels.voxel_size
        )
        return ModelState(
            stamp_ns=stamp_ns,
            frame_count=self._frame,
            parts=parts,
            connections=connections,
            association=tuple(int(a) for a in association),
            part_voxels=LabelledVoxels(stamp_ns, voxels.points, labels, voxels.voxel_size),
        )

    def _published_tree(self, published: set[int]) -> list[tuple[int, int]]:
        """The confirmed connections in contact now, as a maximum spanning forest over their
        frames of contact (ties: the lower ids first)."""
        p = self.params
        candidates = [
            (conn.support, key)
            for key, conn in self._connections.items()
            if conn.support >= p.confirm_frames
            and conn.last_contact == self._frame
            and set(key) <= published
            and self._parts[key[0]].confirmed
            and self._parts[key[1]].confirmed
        ]
        return spanning_forest(published, candidates)

    def _part_state(
        self, pid: int, group: int, axes: np.ndarray, explains: tuple[int, ...], size: float
    ) -> PartState:
        part = self._parts[pid]
        semi = part.semi_axes[np.argmax(np.abs(axes), axis=0)]
        rotation = part.rotation @ axes
        n = max(part.voxels, 1) / (1 + part.missing)
        position_cov = rotation @ np.diag(semi**2 / 5.0) @ rotation.T / n
        rotation_var = (size**2 / 12.0) / (n * float(np.mean(semi**2)) / 5.0)
        covariance = np.zeros((6, 6))
        covariance[:3, :3] = position_cov
        covariance[3:, 3:] = np.eye(3) * rotation_var
        return PartState(
            id=pid,
            group=group,
            semi_axes=semi,
            position=part.centre.copy(),
            rotation=rotation,
            covariance=covariance,
            velocity=part.velocity.copy(),
            observation_count=part.hits,
            frames_missing=part.missing,
            tentative=not part.confirmed,
            ellipsoid_ids=explains,
        )

    def _connection_states(
        self, keys: list[tuple[int, int]], frames: dict[int, np.ndarray], size: float
    ) -> tuple[ConnectionState, ...]:
        """The published connections, their relative-pose statistics over their windows in one
        batch (a chordal mean and the deviations' covariance each)."""
        if not keys:
            return ()
        windows = []
        for a_id, b_id in keys:
            conn, a, b = self._connections[(a_id, b_id)], self._parts[a_id], self._parts[b_id]
            now = (a.rotation.T @ (b.centre - a.centre), a.rotation.T @ b.rotation)
            windows.append(list(conn.window) or [now])
        owner = np.repeat(np.arange(len(keys)), [len(w) for w in windows])
        translations = np.array([t for w in windows for t, _ in w])
        rotations = np.array([r for w in windows for _, r in w])
        counts = np.bincount(owner).astype(float)
        total = np.zeros((len(keys), 3, 3))
        np.add.at(total, owner, rotations)
        u, _, vt = np.linalg.svd(total)
        # The chordal mean: the rotation nearest the sum, right-handed.
        fix = np.ones((len(keys), 3))
        fix[:, 2] = np.sign(np.linalg.det(u @ vt))
        mean_r = (u * fix[:, None, :]) @ vt
        mean_t = (
            np.stack([np.bincount(owner, translations[:, k]) for k in range(3)], axis=1)
            / counts[:, None]
        )
        deviation = np.concatenate(
            [
                translations - mean_t[owner],
                log_so3_batch(np.einsum("kji,kjl->kil", mean_r[owner], rotations)),
            ],
            axis=1,
        )
        cov = np.zeros((len(keys), 6, 6))
        np.add.at(cov, owner, deviation[:, :, None] * deviation[:, None, :])
        # Floored at the jitter of the moment fits (a voxel, 0.1 rad): a short window would
        # otherwise claim a certainty the cuts do not have.
        cov = cov / counts[:, None, None] + np.diag([size**2] * 3 + [0.1**2] * 3)
        states = []
        for k, key in enumerate(keys):
            conn = self._connections[key]
            a, b = self._parts[key[0]], self._parts[key[1]]
            pa, pb = frames[key[0]], frames[key[1]]
            world_a = a.centre + a.rotation @ conn.joint_in_a
            world_b = b.centre + b.rotation @ conn.joint_in_b
            # Into the published axes: translations along a's, rotations about b's.
            to_pub = np.zeros((6, 6))
            to_pub[:3, :3], to_pub[3:, 3:] = pa.T, pb.T
            states.append(
                ConnectionState(
                    part_a=key[0],
                    part_b=key[1],
                    joint_in_a=pa.T @ conn.joint_in_a,
                    joint_in_b=pb.T @ conn.joint_in_b,
                    joint_world=0.5 * (world_a + world_b),
                    joint_residual=float(np.linalg.norm(world_a - world_b)),
                    relative_rotation=pa.T @ mean_r[k] @ pb,
                    relative_translation=pa.T @ mean_t[k],
                    relative_covariance=to_pub @ cov[k] @ to_pub.T,
                    probability=(conn.support + 1) / (self._frame - conn.created + 3),
                    observation_count=self._frame - conn.created + 1,
                    support=conn.support,
                )
            )
        return tuple(states)


def _published_axes(part: _Part) -> np.ndarray:
    """(3, 3) signed permutation from the part's body axes to its published ones: semi-axes
    longest first, right-handed (published rotation = rotation @ this)."""
    order = np.argsort(-part.semi_axes, kind="stable")
    axes = np.eye(3)[:, order]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return axes


class _Overlap:
    """How the frame's ellipsoids and the model's parts share the voxels."""

    def __init__(self, part_labels: np.ndarray, ellipsoid_labels: np.ndarray) -> None:
        both = (part_labels >= 0) & (ellipsoid_labels >= 0)
        pairs, counts, _ = count_pairs(part_labels[both], ellipsoid_labels[both])
        self._holder: dict[int, tuple[int, int]] = {}
        for (pid, e), n in zip(pairs.tolist(), counts.tolist()):
            if e not in self._holder or n > self._holder[e][0]:
                self._holder[e] = (n, pid)
        self._held: dict[int, list[tuple[int, int]]] = {}
        for (pid, e), n in zip(pairs.tolist(), counts.tolist()):
            self._held.setdefault(pid, []).append((e, n))
        for held in self._held.values():
            held.sort(key=lambda t: (-t[1], t[0]))
        ids, sizes = np.unique(part_labels[part_labels >= 0], return_counts=True)
        self._size = dict(zip(ids.tolist(), sizes.tolist()))

    def holder(self, ellipsoid: int) -> int:
        """The part holding most of an ellipsoid's voxels (-1: none; ties: the lower id)."""
        return self._holder.get(ellipsoid, (0, -1))[1]

    def part_size(self, pid: int) -> int:
        """The part's voxels."""
        return self._size.get(pid, 0)

    def of_part(self, pid: int) -> list[tuple[int, int]]:
        """``(ellipsoid id, voxels)`` of the part in each ellipsoid, largest first."""
        return self._held.get(pid, [])

    def joined(self, a: int, b: int, share: float) -> bool:
        """Does one ellipsoid hold at least ``share`` of each part's voxels?"""
        in_a = {e: n / max(self.part_size(a), 1) for e, n in self.of_part(a)}
        return any(
            n / max(self.part_size(b), 1) >= share and in_a.get(e, 0.0) >= share
            for e, n in self.of_part(b)
        )


def _expected_voxels(semi_axes: np.ndarray, size: float) -> np.ndarray:
    """(K,) voxels of edge ``size`` that solid ellipsoids of (K, 3) ``semi_axes`` hold."""
    return 4.0 / 3.0 * np.pi * np.prod(semi_axes, axis=1) / size**3


def _fit_one(
    points: np.ndarray, prior_rotation: np.ndarray, size: float, p: LooseLimbedParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(centre, rotation, semi_axes, fill)`` of one voxel set by moments."""
    fit = fit_moments(
        points,
        np.zeros(len(points), dtype=np.int64),
        prior_rotation[None],
        size,
        observable_gap=p.observable_gap,
    )
    return fit.centre[0], fit.rotation[0], fit.semi_axes[0], float(fit.fill[0])
