"""Tests of the Loose-Limbed model on voxel sequences of known rigid bodies.

Every sequence is built here: solid ellipsoids with a known pose per frame are voxelized on a
lattice, and a *detector* (the decomposition's role) labels the voxels with ellipsoids — the true
bodies, or deliberately wrong cuts — so each test has a known answer.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vgd_ros.core.model.loose_limbed import LooseLimbedModel
from vgd_ros.core.model.params import LooseLimbedParams
from vgd_ros.core.model.state import ModelState
from vgd_ros.core.types import Ellipsoid, LabelledVoxels

FRAME_NS = 33_333_333  # 30 Hz
VOXEL = 0.02


def rot(rotvec) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()


@dataclasses.dataclass(frozen=True)
class Body:
    centre: np.ndarray
    rotation: np.ndarray
    semi_axes: np.ndarray


def body(centre, semi_axes, rotvec=(0.0, 0.0, 0.0)) -> Body:
    return Body(np.asarray(centre, float), rot(rotvec), np.asarray(semi_axes, float))


def voxelize(bodies: list[Body]) -> tuple[np.ndarray, np.ndarray]:
    """Lattice voxel centres inside the bodies, and the body of each (the nearest inside)."""
    lo = np.min([b.centre - b.semi_axes.max() for b in bodies], axis=0) - VOXEL
    hi = np.max([b.centre + b.semi_axes.max() for b in bodies], axis=0) + VOXEL
    start, stop = np.floor(lo / VOXEL), np.ceil(hi / VOXEL)
    axes = [np.arange(a, b) for a, b in zip(start, stop)]
    ijk = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    points = (ijk + 0.5) * VOXEL
    radius = np.stack(
        [
            np.sqrt(np.sum((((points - b.centre) @ b.rotation) / b.semi_axes) ** 2, axis=1))
            for b in bodies
        ],
        axis=1,
    )
    inside = radius.min(axis=1) <= 1.0
    return points[inside], np.argmin(radius[inside], axis=1)


def ellipsoid_of(eid: int, points: np.ndarray) -> Ellipsoid:
    """The detector's ellipsoid of a voxel set (moments, longest axis first)."""
    centre = points.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov((points - centre).T) + 1e-9 * np.eye(3))
    order = np.argsort(-values)
    vectors = vectors[:, order]
    if np.linalg.det(vectors) < 0:
        vectors[:, 2] = -vectors[:, 2]
    axes = (vectors * np.sqrt(5 * values[order])).T
    return Ellipsoid(eid, centre, axes, len(points), 0.1, 0)


def frame(
    bodies: list[Body], cut: list[list[int]] | None = None, *, shuffle: int | None = None
) -> tuple[list[Ellipsoid], LabelledVoxels, np.ndarray]:
    """One frame: the detector's ellipsoids, the labelled voxels, and the true body of each voxel.

    ``cut``: the bodies each detected ellipsoid joins (default: one per body); ``shuffle``: a
    seed to number the ellipsoids in another order.
    """
    points, truth = voxelize(bodies)
    groups = cut if cut is not None else [[k] for k in range(len(bodies))]
    ids = np.arange(len(groups))
    if shuffle is not None:
        ids = np.random.default_rng(shuffle).permutation(len(groups))
    labels = np.full(len(points), -1, dtype=np.int64)
    ellipsoids = []
    for eid, members in zip(ids, groups):
        mask = np.isin(truth, members)
        labels[mask] = eid
        ellipsoids.append(ellipsoid_of(int(eid), points[mask]))
    return ellipsoids, LabelledVoxels(0, points, labels, VOXEL), truth


def run(model: LooseLimbedModel, frames, start: int = 0) -> list[tuple[ModelState, np.ndarray]]:
    out = []
    for i, (ellipsoids, voxels, truth) in enumerate(frames):
        out.append((model.update((start + i + 1) * FRAME_NS, ellipsoids, voxels), truth))
    return out


def part_of_truth(state: ModelState, truth: np.ndarray) -> dict[int, int]:
    """The model part holding most voxels of each true body."""
    labels = state.part_voxels.labels
    out = {}
    for t in np.unique(truth):
        values, counts = np.unique(labels[truth == t], return_counts=True)
        out[int(t)] = int(values[np.argmax(counts)])
    return out


def purity(state: ModelState, truth: np.ndarray) -> float:
    """Share of the voxels whose part is their true body's majority part."""
    mapping = part_of_truth(state, truth)
    return float(np.mean(state.part_voxels.labels == np.vectorize(mapping.get)(truth)))


def hinge(k: int, angle_per_frame: float = 0.05) -> list[Body]:
    """Two limbs joined at the origin, the second swinging about z."""
    upper = body((0.0, -0.1, 0.3), (0.04, 0.1, 0.04))
    a = angle_per_frame * k
    direction = np.array([np.sin(a), np.cos(a), 0.0])
    lower = Body(
        np.array([0.0, 0.0, 0.3]) + 0.09 * direction,
        rot((0.0, 0.0, -a)),
        np.array([0.04, 0.1, 0.04]),
    )
    return [upper, lower]


def test_part_ids_persist_when_the_detector_numbers_ellipsoids_anew():
    model = LooseLimbedModel()
    frames = [frame(hinge(k), shuffle=k) for k in range(12)]
    states = run(model, frames)
    first = part_of_truth(*states[0])
    for state, truth in states:
        assert part_of_truth(state, truth) == first
        assert purity(state, truth) > 0.97


def test_a_single_frame_publishes_tentative_parts_that_list_their_ellipsoids():
    model = LooseLimbedModel()
    ellipsoids, voxels, _truth = frame(hinge(0))
    state = model.update(FRAME_NS, ellipsoids, voxels)
    assert len(state.parts) == 2
    assert all(p.tentative for p in state.parts)
    assert sorted(e for p in state.parts for e in p.ellipsoid_ids) == [0, 1]
    assert state.connections == ()  # a connection needs confirm_frames of contact
    for _ in range(model.params.confirm_frames):
        state = model.update(state.stamp_ns + FRAME_NS, ellipsoids, voxels)
    assert not any(p.tentative for p in state.parts)
    assert [(c.part_a, c.part_b) for c in state.connections] == [(0, 1)]


def test_a_part_that_starts_moving_fast_keeps_its_id():
    """A ball at rest that starts to move 2.8 radii a frame (a hand at 10 frames/s) is off its
    prediction: its part, left without voxels, claims them out to the wider radius."""

    def scene(k: int) -> list[Body]:
        x = 0.14 * max(0, k - 4)
        return [body((0.0, 0.0, 0.3), (0.12, 0.12, 0.2)), body((0.3 + x, 0.0, 0.3), (0.05,) * 3)]

    frames = [frame(scene(k), shuffle=k) for k in range(9)]
    ball_ids = [part_of_truth(s, t)[1] for s, t in run(LooseLimbedModel(), frames)]
    assert ball_ids == [ball_ids[0]] * len(frames)
    narrow = LooseLimbedParams(predicted_outlier_radius=LooseLimbedParams().outlier_radius)
    lost = [part_of_truth(s, t)[1] for s, t in run(LooseLimbedModel(narrow), frames)]
    assert len(set(lost[5:])) == 4  # a new part every frame once it moves


def test_a_limb_that_jumps_sideways_is_reacquired_with_its_id():
    """A thin limb (a forearm at 10 frames/s) that moves 7 of its radii sideways in one frame is
    out of reach of its prediction, even at ``predicted_outlier_radius``; the detection of its
    voxels, one limb length away, re-initializes the lost part instead of starting a new one."""

    def scene(k: int) -> list[Body]:
        x = 0.2 if k >= 5 else 0.0
        return [body((-0.4, 0.0, 0.3), (0.12, 0.12, 0.2)), body((x, 0.0, 0.3), (0.03, 0.2, 0.03))]

    frames = [frame(scene(k), shuffle=k) for k in range(9)]
    limb_ids = [part_of_truth(s, t)[1] for s, t in run(LooseLimbedModel(), frames)]
    assert limb_ids == [limb_ids[0]] * len(frames)
    off = LooseLimbedParams(reacquire_distance=0.0)
    fresh = [part_of_truth(s, t)[1] for s, t in run(LooseLimbedModel(off), frames)]
    assert fresh[5:] == [fresh[5]] * 4
    assert fresh[5] != fresh[4]  # without it: a new part, a new id


def test_the_hinge_joint_is_found_at_the_rotation_centre():
    model = LooseLimbedModel()
    states = run(model, [frame(hinge(k, 0.06)) for k in range(20)])
    state, _ = states[-1]
    (connection,) = state.connections
    error = np.linalg.norm(connection.joint_world - np.array([0.0, 0.0, 0.3]))
    assert error < 1.5 * VOXEL
    assert connection.joint_residual < VOXEL


def test_balls_that_separate_are_never_published_connected():
    model = LooseLimbedModel()
    for k in range(14):
        gap = max(0.0, 0.01 * (k - 6))
        balls = [body((0.0, 0.0, 0.3), (0.06,) * 3), body((0.12 + gap, 0.0, 0.3), (0.06,) * 3)]
        ellipsoids, voxels, _ = frame(balls)
        state = model.update((k + 1) * FRAME_NS, ellipsoids, voxels)
        touching = gap < VOXEL
        if not touching:
            assert state.connections == ()
    assert len(state.parts) == 2
    assert len({p.group for p in state.parts}) == 2


def test_a_body_the_detector_keeps_joining_is_merged_into_the_larger_part():
    params = LooseLimbedParams()
    model = LooseLimbedModel(params)

    # One rigid bar, moving; the first frames' detector cuts it in two (a big and a small piece),
    # every later frame's holds it in one ellipsoid.
    def bar(k: int) -> list[Body]:
        shift = np.array([0.004 * k, 0.0, 0.0])
        return [body(np.array([0.0, 0.0, 0.3]) + shift, (0.16, 0.04, 0.04))]

    def pieces(k: int):
        _ellipsoids, voxels, truth = frame(bar(k))
        left = voxels.points[:, 0] < 0.004 * k - 0.06
        labels = np.where(left, 1, 0)
        cut = [ellipsoid_of(0, voxels.points[~left]), ellipsoid_of(1, voxels.points[left])]
        return cut, LabelledVoxels(0, voxels.points, labels, VOXEL), truth

    states = run(model, [pieces(k) for k in range(3)])
    assert len(states[-1][0].parts) == 2
    big = part_of_truth(*states[-1])[0]
    states = run(model, [frame(bar(k)) for k in range(3, 3 + 2 * params.vote_window)], start=3)
    state, _truth = states[-1]
    assert [p.id for p in state.parts] == [big]
    assert np.all(state.part_voxels.labels == big)


def test_a_bar_the_detector_cuts_somewhere_else_every_frame_stays_one_part():
    """A joint stays where it is in the part; a cut that wanders along a rigid bar (the
    decomposition's pieces of one long part, a shoulder piece one frame, an elbow piece the
    next) is no joint, however often it is made."""

    def bar() -> list[Body]:
        return [body((0.0, 0.0, 0.3), (0.2, 0.04, 0.04))]

    def cut_at(k: int):
        _ellipsoids, voxels, truth = frame(bar())
        x = 0.08 * (-1) ** k  # 4 voxels either side of the middle, alternately
        left = voxels.points[:, 0] < x
        labels = np.where(left, 1, 0)
        cut = [ellipsoid_of(0, voxels.points[~left]), ellipsoid_of(1, voxels.points[left])]
        return cut, LabelledVoxels(0, voxels.points, labels, VOXEL), truth

    frames = [frame(bar()) for _ in range(4)] + [cut_at(k) for k in range(14)]
    assert {len(state.parts) for state, _ in run(LooseLimbedModel(), frames)} == {1}
    anywhere = LooseLimbedParams(split_cut_spread=1e9)
    assert max(len(state.parts) for state, _ in run(LooseLimbedModel(anywhere), frames)) == 2


def test_a_limb_that_bends_is_split_and_stays_split_when_it_straightens():
    params = LooseLimbedParams()
    model = LooseLimbedModel(params)

    # Straight: the detector sees one ellipsoid; bent (frames 6-20): two; straight again.
    def angle(k: int) -> float:
        return 0.0 if k < 6 or k >= 24 else min(0.9, 0.15 * (k - 5))

    def limb(k: int):
        bodies = hinge(0)
        a = angle(k)
        direction = np.array([np.sin(a), np.cos(a), 0.0])
        bodies[1] = Body(
            np.array([0.0, 0.0, 0.3]) + 0.09 * direction,
            rot((0.0, 0.0, -a)),
            bodies[1].semi_axes,
        )
        return frame(bodies, cut=[[0, 1]] if a == 0.0 else None)

    states = run(model, [limb(k) for k in range(6)])
    assert len(states[-1][0].parts) == 1
    (whole,) = [p.id for p in states[-1][0].parts]
    states = run(model, [limb(k) for k in range(6, 24)], start=6)
    bent, truth = states[-1]
    assert len(bent.parts) == 2
    assert whole in part_of_truth(bent, truth).values()
    assert purity(bent, truth) > 0.9
    after = run(model, [limb(k) for k in range(24, 24 + 2 * params.vote_window)], start=24)
    straight, truth = after[-1]
    assert sorted(p.id for p in straight.parts) == sorted(p.id for p in bent.parts)
    assert purity(straight, truth) > 0.9


def test_a_new_object_gets_a_new_part_and_the_others_keep_theirs():
    model = LooseLimbedModel()
    states = run(model, [frame(hinge(k)) for k in range(5)])
    before = {p.id for p in states[-1][0].parts}
    bodies = [*hinge(5), body((0.5, 0.0, 0.3), (0.05,) * 3)]
    state = model.update(6 * FRAME_NS, *frame(bodies)[:2])
    ids = {p.id for p in state.parts}
    assert before < ids
    assert len(ids - before) == 1
    (new,) = [p for p in state.parts if p.id not in before]
    assert new.tentative
    assert np.linalg.norm(new.position - np.array([0.5, 0.0, 0.3])) < VOXEL


def test_a_part_without_voxels_is_removed_after_max_missing_frames():
    params = LooseLimbedParams(max_missing=2, published_missing=1)
    model = LooseLimbedModel(params)
    states = run(model, [frame(hinge(0)) for _ in range(4)])
    assert len(states[-1][0].parts) == 2
    ball = [hinge(0)[0]]
    seen = []
    for k in range(4):
        state = model.update((5 + k) * FRAME_NS, *frame(ball)[:2])
        seen.append(len(state.parts))
    assert seen == [2, 1, 1, 1]  # published while missing <= 1, removed after 2
    assert len(model._parts) == 1


def test_a_model_that_loses_its_data_restarts_from_the_decomposition():
    model = LooseLimbedModel()
    run(model, [frame(hinge(0)) for _ in range(4)])
    far = [body((2.0, 2.0, 0.3), (0.05,) * 3)]
    state = model.update(5 * FRAME_NS, *frame(far)[:2])
    assert len(state.parts) == 1
    assert state.parts[0].tentative
    assert state.parts[0].id >= 2  # ids are never reused


def test_two_runs_give_identical_states():
    frames = [frame(hinge(k), shuffle=k) for k in range(8)]
    a = run(LooseLimbedModel(), frames)[-1][0]
    b = run(LooseLimbedModel(), frames)[-1][0]
    assert [p.id for p in a.parts] == [p.id for p in b.parts]
    for pa, pb in zip(a.parts, b.parts):
        assert np.array_equal(pa.position, pb.position)
        assert np.array_equal(pa.rotation, pb.rotation)
    assert np.array_equal(a.part_voxels.labels, b.part_voxels.labels)


def test_published_axes_are_longest_first_and_right_handed():
    model = LooseLimbedModel()
    (state, _), *_ = run(model, [frame(hinge(3))])
    for part in state.parts:
        assert np.all(np.diff(part.semi_axes) <= 0)
        assert np.isclose(np.linalg.det(part.rotation), 1.0)


def test_stamps_must_increase():
    model = LooseLimbedModel()
    ellipsoids, voxels, _ = frame(hinge(0))
    model.update(2 * FRAME_NS, ellipsoids, voxels)
    with pytest.raises(ValueError, match="stamp"):
        model.update(2 * FRAME_NS, ellipsoids, voxels)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("em_iterations", 0),
        ("outlier_radius", 0.0),
        ("shape_rate", 1.5),
        ("merge_share", 0.0),
        ("joint_weight", -1.0),
        ("reacquire_distance", float("nan")),
        ("split_cut_spread", 0.0),
        ("vote_window", True),
    ],
)
def test_invalid_params_name_the_field(name: str, value: object):
    with pytest.raises(ValueError, match=name):
        LooseLimbedParams(**{name: value})


def test_frames_without_ellipsoids_or_voxels_leave_an_empty_model():
    model = LooseLimbedModel()
    _, voxels, _ = frame(hinge(0))
    unlabelled = LabelledVoxels(0, voxels.points, np.full(len(voxels.points), -1), VOXEL)
    state = model.update(FRAME_NS, [], unlabelled)
    assert state.parts == ()
    assert np.all(state.part_voxels.labels == -1)
    empty = LabelledVoxels(0, np.zeros((0, 3)), np.zeros(0, np.int64), VOXEL)
    assert model.update(2 * FRAME_NS, [], empty).parts == ()
