"""Tests of the Loose-Limbed model on synthetic sequences of moving rigid bodies.

Every sequence is built here from known rigid bodies (centre, rotation, semi-axes per frame);
the decomposition's outputs (ellipsoids with ambiguous axes, joints at contacts) are derived from
them with seeded noise, so each test has a known answer.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vgd_ros.core.model.loose_limbed import LooseLimbedModel, LooseLimbedParams, ModelState
from vgd_ros.core.types import Ellipsoid, Joint

FRAME_NS = 33_333_333  # 30 Hz


def rot(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()


def angle(r: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(r).as_rotvec()))


def ellipsoid(
    eid: int,
    center: np.ndarray,
    rotation: np.ndarray,
    semi_axes: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    center_noise: float = 0.001,
    rotation_noise: float = 0.005,
    length_noise: float = 0.0,
) -> Ellipsoid:
    """An observed ellipsoid: noisy, axes sorted longest first, random signs, right-handed."""
    lengths = np.asarray(semi_axes, dtype=float).copy()
    c = np.asarray(center, dtype=float).copy()
    r = np.asarray(rotation, dtype=float).copy()
    signs = np.ones(3)
    if rng is not None:
        c += rng.normal(0, center_noise, 3)
        r = rot(rng.normal(0, rotation_noise, 3)) @ r
        lengths += rng.normal(0, length_noise, 3) if length_noise else 0.0
        signs = rng.choice([-1.0, 1.0], 3)
    order = np.argsort(-lengths, kind="stable")
    axes = (r[:, order] * signs).T * lengths[order][:, None]
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    n_voxels = int(4 / 3 * np.pi * np.prod(lengths) / 0.02**3)
    return Ellipsoid(eid, c, axes, n_voxels, 0.1, 0)


def joint(jid: int, a: int, b: int, position: np.ndarray, ca: np.ndarray, cb: np.ndarray) -> Joint:
    position = np.asarray(position, dtype=float)
    return Joint(jid, min(a, b), max(a, b), position, ca - position, cb - position, 10)


def run(frames: list[tuple[list[Ellipsoid], list[Joint]]], **params: object) -> list[ModelState]:
    model = LooseLimbedModel(LooseLimbedParams(**params))  # type: ignore[arg-type]
    return [model.update((t + 1) * FRAME_NS, e, j) for t, (e, j) in enumerate(frames)]


def hinge_sequence(n_frames: int = 60, seed: int = 0):
    """Two bodies on a spherical joint, rotating relative to each other about varying axes.

    Returns the frames and the true joint position of each frame. The observed joint carries a
    constant bias of about 2 cm, as a contact midpoint off the rotation centre would.
    """
    rng = np.random.default_rng(seed)
    bias = np.array([0.015, 0.0, -0.012])
    frames, truth = [], []
    for t in range(n_frames):
        s = t / 30.0
        j = np.array([0.1 * s, 0.05 * s, 1.0])
        ra = rot([0.0, 0.0, 0.3 * np.sin(1.5 * s)])
        rel = rot([0.5 * np.sin(3.0 * s), 0.6 * np.sin(2.1 * s + 0.5), 0.7 * np.sin(4.0 * s)])
        rb = ra @ rel
        ca = j - ra @ np.array([0.22, 0.0, 0.0])
        cb = j + rb @ np.array([0.19, 0.0, 0.0])
        ea = ellipsoid(0, ca, ra, np.array([0.2, 0.05, 0.035]), rng)
        eb = ellipsoid(1, cb, rb, np.array([0.17, 0.045, 0.03]), rng)
        jo = joint(0, 0, 1, j + bias + rng.normal(0, 0.003, 3), ca, cb)
        frames.append(([ea, eb], [jo]))
        truth.append(j)
    return frames, truth


def test_hinge_gives_one_connection_at_the_rotation_centre() -> None:
    frames, truth = hinge_sequence()
    states = run(frames)
    last = states[-1]
    assert len(last.parts) == 2
    assert len(last.connections) == 1
    conn = last.connections[0]
    error = np.linalg.norm(conn.joint_world - truth[-1])
    assert error < 0.01  # well inside a 2 cm voxel, and better than the 2 cm observation bias
    assert conn.probability > 0.9
    assert set(last.association) == {conn.part_a, conn.part_b}


def test_rigidly_attached_parts_are_merged() -> None:
    rng = np.random.default_rng(1)
    frames = []
    for t in range(30):
        s = t / 30.0
        r = rot([0.2 * s, 0.4 * np.sin(s), 0.8 * s])
        c = np.array([0.3 * s, -0.1 * s, 0.8])
        ca, cb = c + r @ np.array([-0.15, 0, 0]), c + r @ np.array([0.1, 0, 0])
        ea = ellipsoid(0, ca, r, np.array([0.15, 0.06, 0.05]), rng)
        eb = ellipsoid(1, cb, r, np.array([0.1, 0.05, 0.04]), rng)
        frames.append(([ea, eb], [joint(0, 0, 1, c, ca, cb)]))
    states = run(frames)
    assert len(states[5].parts) == 2
    last = states[-1]
    assert len(last.parts) == 1
    assert last.association[0] == last.association[1] == last.parts[0].id
    assert last.connections == ()
    # Combined shape = the solid ellipsoid with the union's second moments. Along the long axis,
    # volume weights 0.692 / 0.308, centroid -0.073 m, variance
    # 0.692 (0.15²/5 + 0.077²) + 0.308 (0.1²/5 + 0.173²) = 0.0171 m² → sqrt(5 · 0.0171) = 0.292 m.
    np.testing.assert_allclose(last.parts[0].semi_axes[0], 0.292, atol=0.005)


def test_parts_at_rest_are_not_merged() -> None:
    """Still neighbours keep a constant relative pose whatever joins them: no merge evidence."""
    rng = np.random.default_rng(5)
    r = rot([0.0, 0.0, 0.3])
    c = np.array([0.1, 0.2, 0.8])
    ca, cb = c + r @ np.array([-0.15, 0, 0]), c + r @ np.array([0.1, 0, 0])
    frames = [
        (
            [
                ellipsoid(0, ca, r, np.array([0.15, 0.06, 0.05]), rng),
                ellipsoid(1, cb, r, np.array([0.1, 0.05, 0.04]), rng),
            ],
            [joint(0, 0, 1, c, ca, cb)],
        )
        for _ in range(40)
    ]
    last = run(frames)[-1]
    assert len(last.parts) == 2
    assert len(last.connections) == 1
    # one threshold at 0 leaves only the other in the test: still no motion
    assert len(run(frames, merge_min_rotation=0.0)[-1].parts) == 2
    assert len(run(frames, merge_min_translation=0.0)[-1].parts) == 2
    merged = run(frames, merge_min_translation=0.0, merge_min_rotation=0.0)[-1]
    assert len(merged.parts) == 1


def turning_pair(big_first: bool) -> list[tuple[list[Ellipsoid], list[Joint]]]:
    """A large part turning about its own centre (0.25 rad), a small one fixed to it 0.35 m out."""
    rng = np.random.default_rng(6)
    frames = []
    for t in range(40):
        r = rot([0.0, 0.0, 0.25 * np.sin(t / 6.0)])
        ca = np.array([0.0, 0.0, 0.8])
        cb = ca + r @ np.array([0.35, 0.0, 0.0])
        big = ellipsoid(0, ca, r, np.array([0.25, 0.08, 0.06]), rng)
        small = ellipsoid(1, cb, r, np.array([0.1, 0.05, 0.04]), rng)
        pair = [big, small] if big_first else [small, big]
        pair = [dataclasses.replace(e, id=i) for i, e in enumerate(pair)]
        contact = ca + r @ np.array([0.25, 0.0, 0.0])
        frames.append((pair, [joint(0, 0, 1, contact, pair[0].center, pair[1].center)]))
    return frames


@pytest.mark.parametrize("big_first", [True, False])
def test_the_merge_sees_the_motion_of_either_centre(big_first: bool) -> None:
    # Translation only: the large part's centre stays, the small one's sweeps 9 cm.
    frames = turning_pair(big_first)
    assert len(run(frames, merge_min_rotation=0.0)[-1].parts) == 1
    assert len(run(frames, merge_min_rotation=0.0, merge_min_translation=0.1)[-1].parts) == 2


def test_the_merge_sees_a_turn_without_translation() -> None:
    frames = turning_pair(big_first=True)
    assert len(run(frames, merge_min_translation=0.0)[-1].parts) == 1
    assert len(run(frames, merge_min_translation=0.0, merge_min_rotation=0.5)[-1].parts) == 2


def test_a_part_whose_sub_volumes_bend_is_split() -> None:
    rng = np.random.default_rng(2)
    whole = np.array([0.3, 0.06, 0.05])
    half = np.array([0.15, 0.06, 0.05])
    hinge = np.array([0.0, 0.0, 1.0])
    frames = []
    for t in range(25):
        if t < 8:
            frames.append(([ellipsoid(0, hinge, np.eye(3), whole, rng)], []))
            continue
        bend = rot([0.0, 0.0, 0.08 * (t - 7)])
        ca = hinge - np.array([0.15, 0.0, 0.0])
        cb = hinge + bend @ np.array([0.15, 0.0, 0.0])
        ea = ellipsoid(0, ca, np.eye(3), half, rng)
        eb = ellipsoid(1, cb, bend, half, rng)
        frames.append(([ea, eb], [joint(0, 0, 1, hinge, ca, cb)]))
    # Composition is opt-in (off by default: it joins the two true parts an under-segmented
    # ellipsoid covered); without it the two halves are two tracks from the first frame on.
    assert len(set(run(frames)[8].association)) == 2
    states = run(frames, compose_region_scale=1.0)
    original = states[0].association[0]
    # Published from the third frame on (confirm_part_frames); composed first, not yet split.
    assert [len(s.parts) for s in states[:9]] == [0, 0] + [1] * 7
    last = states[-1]
    assert len(last.parts) == 2
    assert original in {p.id for p in last.parts}
    assert len(last.connections) == 1
    assert np.linalg.norm(last.connections[0].joint_world - hinge) < 0.03


def test_connection_between_separating_balls_is_dropped() -> None:
    rng = np.random.default_rng(3)
    frames = []
    for t in range(30):
        move = max(t - 4, 0) / 30.0
        ca = np.array([-0.1 - 0.6 * move, 0.3 * move, 0.5])
        cb = np.array([0.08 + 0.6 * move, -0.2 * move, 0.5])
        ea = ellipsoid(0, ca, np.eye(3), np.full(3, 0.1), rng)
        eb = ellipsoid(1, cb, np.eye(3), np.full(3, 0.08), rng)
        joints = [joint(0, 0, 1, (ca + cb) / 2, ca, cb)] if t < 5 else []
        frames.append(([ea, eb], joints))
    states = run(frames)
    assert len(states[4].connections) == 1
    last = states[-1]
    assert len(last.parts) == 2
    assert last.connections == ()


def test_a_connection_is_published_once_confirmed() -> None:
    frames, _ = hinge_sequence(n_frames=12)
    states = run(frames, confirm_frames=4)
    assert [len(s.connections) for s in states[:3]] == [0, 0, 0]
    assert all(len(s.connections) == 1 for s in states[3:])
    assert [s.connections[0].support for s in states[3:6]] == [4, 5, 6]


def test_contact_that_stops_is_dropped_after_the_contact_window() -> None:
    frames, _ = hinge_sequence(n_frames=40)
    # The bodies keep moving as on a hinge, but the decomposition stops seeing them touch.
    frames = [(e, j if t < 15 else []) for t, (e, j) in enumerate(frames)]
    states = run(frames, contact_window=10)
    assert len(states[23].connections) == 1
    assert states[24].connections == ()
    assert len(states[-1].parts) == 2


def chain_with_shortcut(n_frames: int = 20, seed: int = 7):
    """Three bodies in an L, moving as one: 0-1 and 1-2 seen touching every frame, 0-2 (a hand
    resting on a hip) in every other frame. Every contact is consistent with a joint."""
    rng = np.random.default_rng(seed)
    shape = np.array([0.1, 0.04, 0.03])
    local = [np.array([0.0, 0.0, 0.0]), np.array([0.2, 0.0, 0.0]), np.array([0.2, 0.2, 0.0])]
    local_r = [np.eye(3), np.eye(3), rot([0.0, 0.0, np.pi / 2])]
    frames = []
    for t in range(n_frames):
        s = t / 30.0
        r = rot([0.0, 0.2 * s, 0.5 * s])
        centers = [np.array([0.1 * s, 0.0, 1.0]) + r @ x for x in local]
        es = [ellipsoid(k, centers[k], r @ local_r[k], shape, rng) for k in range(3)]
        pairs = [(0, 1), (1, 2)] + ([(0, 2)] if t % 2 == 0 else [])
        js = [
            joint(n, a, b, 0.5 * (centers[a] + centers[b]), centers[a], centers[b])
            for n, (a, b) in enumerate(pairs)
        ]
        frames.append((es, js))
    return frames


def test_published_structure_is_the_spanning_tree_of_most_support() -> None:
    states = run(chain_with_shortcut(), merge_window=1000, contact_window=3)
    last = states[-1]
    assert len(last.parts) == 3
    published = {(c.part_a, c.part_b) for c in last.connections}
    ids = [last.association[k] for k in range(3)]
    chain = {tuple(sorted((ids[0], ids[1]))), tuple(sorted((ids[1], ids[2])))}
    assert published == chain  # the 0-2 shortcut is seen half as often: left out of the tree
    assert all(c.support >= 15 for c in last.connections)


def body_with_pieces(n_frames: int = 12, seed: int = 8):
    """One body (semi-axis 0.25 m along x) moving along x; from frame 4 on the decomposition
    also cuts off a sliver deep inside it (0.1 m from its centre, radius 0.4 of the body's
    ellipsoid), a sliver at its tip (radius 0.8) and a small phantom blob just outside it
    (radius 1.2)."""
    rng = np.random.default_rng(seed)
    big = np.array([0.25, 0.06, 0.05])
    frames = []
    for t in range(n_frames):
        c = np.array([0.02 * t, 0.0, 1.0])
        es = [ellipsoid(0, c, np.eye(3), big, rng)]
        if t >= 4:
            es.append(ellipsoid(1, c + np.array([0.1, 0.0, 0.0]), np.eye(3), np.full(3, 0.03)))
            es.append(ellipsoid(2, c + np.array([0.2, 0.0, 0.0]), np.eye(3), np.full(3, 0.03)))
            es.append(ellipsoid(3, c + np.array([-0.3, 0.0, 0.0]), np.eye(3), np.full(3, 0.028)))
        frames.append((es, []))
    return frames


def test_only_fragments_deep_inside_a_part_take_its_id() -> None:
    frames = body_with_pieces()
    # 14, 14 and 12 voxels (2 cm voxels): the three pieces are fragments.
    assert [e.n_voxels < 40 for e in frames[-1][0]] == [False, True, True, True]
    states = run(frames)
    body = states[0].association[0]
    for state in states[4:]:
        assert state.association[0] == state.association[1] == body
        # The tip sliver and the phantom are not assumed to be the body's: own parts.
        assert len({body, state.association[2], state.association[3]}) == 3
    # Within twice the body (the previous default) all three take its id; with 0, none.
    assert all(len(set(s.association)) == 1 for s in run(frames, fragment_region_scale=2.0))
    assert len(set(run(frames, fragment_region_scale=0.0)[4].association)) == 4


def test_a_left_over_part_inside_a_grown_region_keeps_its_own_id() -> None:
    """A thigh (part 0) is seen for 6 frames as one ellipsoid that also covers the shank (an
    under-segmented frame sequence), then as thigh and shank: the shank's centre lies just
    outside the thigh's grown ellipsoid (radius 1.08). Without evidence over frames it must not
    take the thigh's id, neither by composition nor by absorption."""
    rng = np.random.default_rng(11)
    frames = []
    for t in range(12):
        if t < 6:
            whole = ellipsoid(0, np.array([0.0, 0.0, 1.0]), np.eye(3), np.array([0.4, 0.06, 0.06]))
            frames.append(([whole], []))
            continue
        thigh = ellipsoid(
            0, np.array([-0.2, 0.0, 1.0]), np.eye(3), np.array([0.2, 0.06, 0.06]), rng
        )
        shank = ellipsoid(
            1, np.array([0.2, 0.0, 1.0]), np.eye(3), np.array([0.2, 0.05, 0.05]), rng
        )
        frames.append(([thigh, shank], []))
    states = run(frames)
    assert all(len(set(s.association)) == 2 for s in states[6:])
    # Absorption of larger left-over ellipsoids (off by default) joins them.
    assert len(set(run(frames, absorb_region_scale=1.5)[6].association)) == 1
    # So does composition (off by default): the grown part's region holds both centres.
    assert len(set(run(frames, compose_region_scale=1.0)[6].association)) == 1


def test_a_small_part_on_its_own_keeps_its_id() -> None:
    rng = np.random.default_rng(10)
    frames = []
    for t in range(20):
        hand = ellipsoid(0, np.array([0.03 * t, 0.5, 1.0]), np.eye(3), np.full(3, 0.03), rng)
        body = ellipsoid(1, np.array([0.0, 0.0, 1.0]), np.eye(3), np.array([0.2, 0.1, 0.1]), rng)
        frames.append(([hand, body], []))
    states = run(frames)
    assert frames[0][0][0].n_voxels < 40  # a fragment, matched in the second pass
    assert {s.association[0] for s in states} == {states[0].association[0]}
    # Both published once confirmed (confirm_part_frames = 3), and from then on.
    assert all(len(s.parts) == 2 for s in states[2:])


def test_two_tracks_that_keep_overlapping_are_merged() -> None:
    rng = np.random.default_rng(9)
    shape = np.full(3, 0.1)
    frames = []
    for t in range(12):
        gap = 0.25 if t < 4 else 0.05  # side by side, then (re-cut) one inside the other
        ca, cb = np.array([0.0, 0.0, 1.0]), np.array([gap, 0.0, 1.0])
        frames.append(
            (
                [ellipsoid(0, ca, np.eye(3), shape, rng), ellipsoid(1, cb, np.eye(3), shape, rng)],
                [],
            )
        )
    states = run(frames, overlap_frames=3)
    # Published from the third frame on (confirm_part_frames).
    assert [len(s.parts) for s in states[:6]] == [0, 0, 2, 2, 2, 2]
    assert len(states[6].parts) == 1
    assert len(states[-1].parts) == 1
    assert len(run(frames, overlap_scale=0.0)[-1].parts) == 2


def test_ids_are_stable_under_translation_with_shuffled_input() -> None:
    rng = np.random.default_rng(4)
    shapes = [
        np.array(s)
        for s in (
            [0.2, 0.05, 0.04],
            [0.1, 0.1, 0.08],
            [0.15, 0.07, 0.03],
            [0.12, 0.06, 0.06],
            [0.25, 0.1, 0.05],
            [0.09, 0.05, 0.04],
        )
    ]
    starts = [np.array([x, y, 0.5]) for x in (0.0, 0.6, 1.2) for y in (0.0, 0.6)]
    rotations = [rot(rng.normal(0, 1, 3)) for _ in shapes]
    velocity = np.array([1.5, 0.5, 0.0]) / 30.0
    frames, orders = [], []
    for t in range(30):
        order = rng.permutation(len(shapes))
        es = [
            ellipsoid(i, starts[k] + t * velocity, rotations[k], shapes[k], rng)
            for i, k in enumerate(order)
        ]
        frames.append((es, []))
        orders.append(order)
    states = run(frames)
    ids = np.empty((30, len(shapes)), dtype=int)
    for t, (state, order) in enumerate(zip(states, orders)):
        ids[t, order] = state.association
    assert all(len(set(ids[:, k])) == 1 for k in range(len(shapes)))
    assert len(set(ids[0])) == len(shapes)
    assert len(states[-1].parts) == len(shapes)


def test_axis_sign_flips_and_swaps_keep_identity_and_orientation() -> None:
    rng = np.random.default_rng(5)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    shape = np.array([0.2, 0.1, 0.097])
    truths, frames = [], []
    for t in range(40):
        r = rot(axis * t / 30.0) @ rot([0.1, 0.2, 0.3])
        truths.append(r)
        frames.append(
            ([ellipsoid(0, np.array([0, 0, 1.0]), r, shape, rng, length_noise=0.002)], [])
        )
    # Published from the third frame on (confirm_part_frames); one track all along.
    states = run(frames)[2:]
    truths = truths[2:]
    assert {s.association[0] for s in states} == {0}
    assert {s.parts[0].id for s in states} == {0}
    assert all(len(s.parts) == 1 for s in states)
    r0 = states[0].parts[0].rotation
    for state, truth in zip(states, truths):
        estimated = state.parts[0].rotation @ r0.T
        assert angle(estimated.T @ (truth @ truths[0].T)) < 0.03
    np.testing.assert_allclose(states[-1].parts[0].semi_axes[0], 0.2, atol=0.003)
    np.testing.assert_allclose(
        np.sort(states[-1].parts[0].semi_axes[1:]), [0.097, 0.1], atol=0.003
    )


def test_two_runs_give_identical_states() -> None:
    frames, _ = hinge_sequence(n_frames=30)
    first, second = run(frames), run(frames)
    for a, b in zip(first, second):
        assert a.association == b.association
        for pa, pb in zip(a.parts + a.connections, b.parts + b.connections, strict=True):
            for f in dataclasses.fields(pa):
                va, vb = getattr(pa, f.name), getattr(pb, f.name)
                assert np.array_equal(va, vb), f.name


def test_bp_keeps_the_hinge_parts_consistent() -> None:
    frames, truth = hinge_sequence(n_frames=40, seed=6)
    with_bp = run(frames)[-1]
    without = run(frames, enable_bp=False)[-1]
    for state in (with_bp, without):
        assert len(state.connections) == 1
    # BP pulls the two parts towards a common joint point.
    assert with_bp.connections[0].joint_residual <= without.connections[0].joint_residual + 1e-3
    assert np.linalg.norm(with_bp.connections[0].joint_world - truth[-1]) < 0.01


def test_unseen_parts_are_removed_after_max_missing_frames() -> None:
    e = ellipsoid(0, np.zeros(3), np.eye(3), np.array([0.1, 0.05, 0.04]))
    # Published from its first frame and while unseen, so the count shows the track's removal.
    params = LooseLimbedParams(max_missing=2, confirm_part_frames=1, published_missing=2)
    model = LooseLimbedModel(params)
    assert len(model.update(1, [e], []).parts) == 1
    counts = [len(model.update(t, [], []).parts) for t in (2, 3, 4)]
    assert counts == [1, 1, 0]


def test_a_tentative_part_is_published_only_once_confirmed() -> None:
    """A body seen every frame; a sliver beside it for two frames only (4 and 5)."""
    rng = np.random.default_rng(12)
    frames = []
    for t in range(10):
        es = [ellipsoid(0, np.array([0.0, 0.0, 1.0]), np.eye(3), np.array([0.2, 0.06, 0.05]), rng)]
        if t in (4, 5):
            es.append(ellipsoid(1, np.array([0.6, 0.0, 1.0]), np.eye(3), np.full(3, 0.05), rng))
        frames.append((es, []))
    states = run(frames, confirm_part_frames=3)
    body = states[0].association[0]
    assert [len(s.parts) for s in states] == [0, 0] + [1] * 8
    assert {p.id for s in states for p in s.parts} == {body}
    # The sliver has a track of its own (association) that never enters the model.
    sliver = states[4].association[1]
    assert sliver != body
    assert states[5].association[1] == sliver
    # With confirm_part_frames = 2 its two frames confirm it, under the same id.
    assert [p.id for p in run(frames, confirm_part_frames=2)[5].parts] == [body, sliver]


def test_a_vanished_part_leaves_the_published_model_after_its_window() -> None:
    """A ball seen in frames 0-5, hidden in 6-8, seen again from 9 on at the same place."""
    rng = np.random.default_rng(13)
    frames = []
    for t in range(12):
        es = [ellipsoid(0, np.array([0.0, 0.0, 1.0]), np.eye(3), np.array([0.2, 0.06, 0.05]), rng)]
        if not 6 <= t <= 8:
            es.append(ellipsoid(1, np.array([0.6, 0.0, 1.0]), np.eye(3), np.full(3, 0.08), rng))
        frames.append((es, []))
    states = run(frames, published_missing=1, max_missing=5)
    ball = states[0].association[1]
    published = [ball in {p.id for p in s.parts} for s in states]
    # Unseen at 6 (1 frame, within the window), left out at 7 and 8, back under its id at 9.
    assert published == [
        False,
        False,
        True,
        True,
        True,
        True,
        True,
        False,
        False,
        True,
        True,
        True,
    ]
    assert states[9].association[1] == ball
    # Past max_missing the track itself is gone: the ball comes back as a new, tentative track.
    late = run(frames, published_missing=1, max_missing=2)
    assert late[9].association[1] != ball
    assert ball not in {p.id for p in late[9].parts}


def test_an_unseen_part_whose_place_another_part_took_is_not_published() -> None:
    """A rod tracked in frames 0-5; from frame 6 on the decomposition gives, at the same place,
    a ball too unlike the rod for its track, so a second track starts there; a second rod 0.6 m
    away goes unseen in frames 6-7 with its place empty."""
    rod = np.array([0.2, 0.06, 0.05])
    frames = []
    for t in range(9):
        here = np.array([0.0, 0.0, 1.0])
        es = [ellipsoid(0, here, np.eye(3), rod if t < 6 else np.full(3, 0.25))]
        if not 6 <= t <= 7:
            es.append(ellipsoid(1, np.array([0.8, 0.0, 1.0]), np.eye(3), rod))
        frames.append((es, []))
    params = dict(confirm_part_frames=2, published_missing=3, overlap_scale=0.0)
    states = run(frames, **params)
    first, other = states[5].association
    second = states[6].association[0]
    assert second != first
    # Frame 7: the new track is confirmed and seen where the first one was last seen, which is
    # left out; the other rod, unseen too but with nothing in its place, stays.
    assert {p.id for p in states[7].parts} == {second, other}
    # Without the rule the first track is published beside the second.
    assert {p.id for p in run(frames, replaced_region_scale=0.0, **params)[7].parts} == {
        first,
        second,
        other,
    }


def test_a_confirmed_track_is_preferred_to_a_tentative_one() -> None:
    """A body confirmed over 5 frames; a second piece appears 6 cm beside it for one frame;
    next frame one ellipsoid lies halfway. The new track's larger position uncertainty (its
    velocity is unknown) makes it the cheaper match without the tentative cost."""
    shape = np.array([0.1, 0.08, 0.06])
    frames = [([ellipsoid(0, np.array([0.0, 0.0, 1.0]), np.eye(3), shape)], []) for _ in range(5)]
    frames.append(
        (
            [
                ellipsoid(0, np.array([0.0, 0.0, 1.0]), np.eye(3), shape),
                ellipsoid(1, np.array([0.0, 0.06, 1.0]), np.eye(3), shape),
            ],
            [],
        )
    )
    frames.append(([ellipsoid(0, np.array([0.0, 0.03, 1.0]), np.eye(3), shape)], []))
    body = run(frames)[0].association[0]
    assert run(frames)[-1].association == (body,)
    assert run(frames, tentative_cost=0.0)[-1].association != (body,)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("gate_cost", 0.0),
        ("max_missing", -1),
        ("hit_rate", 1.0),
        ("joint_forgetting", 1.5),
        ("merge_window", 1),
        ("position_std", float("nan")),
        ("replaced_region_scale", -1.0),
        ("merge_min_rotation", -0.1),
    ],
)
def test_invalid_params_name_the_field(name: str, value: object) -> None:
    with pytest.raises(ValueError, match=name):
        LooseLimbedParams(**{name: value})  # type: ignore[arg-type]


def test_stamps_must_increase() -> None:
    model = LooseLimbedModel()
    model.update(10, [], [])
    with pytest.raises(ValueError, match="stamp_ns"):
        model.update(10, [], [])


def test_model_message_quaternions_equal_the_per_rotation_conversion() -> None:
    from vgd_ros.conversions.model import model_to_msg
    from vgd_ros.core.rotations import matrix_to_quaternion

    frames, _ = hinge_sequence(n_frames=20)
    state = run(frames)[-1]
    assert state.parts
    assert state.connections
    msg = model_to_msg(state, frame_id="world")
    poses = [p.pose.pose for p in msg.parts] + [c.relative_pose.pose for c in msg.connections]
    rotations = [p.rotation for p in state.parts] + [
        c.relative_rotation for c in state.connections
    ]
    for pose, rotation in zip(poses, rotations, strict=True):
        q = pose.orientation
        assert np.array_equal([q.x, q.y, q.z, q.w], matrix_to_quaternion(rotation))


def test_a_centre_sliding_along_the_long_axis_stays_with_its_part() -> None:
    """Two parallel limbs (long along x) confirmed over 5 frames; then only one ellipsoid, 10 cm
    along the first limb's axis (its cut moved) and 7 cm across the second's. Isotropic
    distance (the default) gives it to the second limb; the extent term to the first."""
    shape = np.array([0.2, 0.05, 0.05])
    first, second = np.array([0.0, 0.0, 1.0]), np.array([0.1, 0.07, 1.0])
    frames = [
        ([ellipsoid(0, first, np.eye(3), shape), ellipsoid(1, second, np.eye(3), shape)], [])
        for _ in range(5)
    ]
    frames.append(([ellipsoid(0, np.array([0.1, 0.0, 1.0]), np.eye(3), shape)], []))
    states = run(frames, association_extent_scale=0.6)
    limbs = states[0].association
    assert states[-1].association == (limbs[0],)
    assert run(frames)[-1].association == (limbs[1],)


def test_an_unseen_part_is_published_where_it_was_last_seen() -> None:
    """Two jointed bodies moving at 1.5 m/s; body b goes unseen for ``published_missing`` frames
    while a, its neighbour, keeps moving."""
    rng = np.random.default_rng(21)
    step = np.array([1.5, 0.0, 0.0]) / 30.0
    frames = []
    for t in range(34):
        j = np.array([0.0, 0.0, 1.0]) + t * step
        rb = rot([0.0, 0.0, 0.4 * np.sin(t / 5.0)])
        ca = j - np.array([0.22, 0.0, 0.0])
        cb = j + rb @ np.array([0.19, 0.0, 0.0])
        es = [ellipsoid(0, ca, np.eye(3), np.array([0.2, 0.05, 0.035]), rng)]
        js = []
        if t < 32:
            es.append(ellipsoid(1, cb, rb, np.array([0.17, 0.045, 0.03]), rng))
            js.append(joint(0, 0, 1, j, ca, cb))
        frames.append((es, js))

    def drift(**params: object) -> list[float]:
        states = run(frames, published_missing=2, **params)
        b = states[31].association[1]
        seen = states[31].part(b).position
        return [float(np.linalg.norm(states[t].part(b).position - seen)) for t in (32, 33)]

    assert max(drift()) < 0.02
    # At its prediction instead, the velocity carries it off by several centimetres a frame.
    assert max(drift(hold_unseen_pose=False)) > 0.05
