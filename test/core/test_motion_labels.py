"""The motion refinement of voxel part labels, on scripted blocks with a jittering cut."""

from __future__ import annotations

import numpy as np
import pytest

from vgd_ros.core.decomposition.labels import ellipsoid_voxels, voxel_points
from vgd_ros.core.model.motion_labels import (
    MotionLabeller,
    MotionLabelParams,
    part_voxels,
)
from vgd_ros.core.types import DecompositionResult, GridGeometry, LabelledVoxels, OccupancyGrid

SIZE = 0.02  # voxel edge, metres
EYE = np.eye(3)


def bar(offset_voxels: np.ndarray) -> np.ndarray:
    """Voxel centres of a 20 x 4 x 4 bar whose first voxel is at ``offset_voxels``."""
    i, j, k = np.meshgrid(np.arange(20), np.arange(4), np.arange(4), indexing="ij")
    ijk = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1)
    return (ijk + offset_voxels) * SIZE + 0.001  # off the lattice origin: any anchor works


def cut_sequence(n_frames: int = 24, seed: int = 0):
    """Two parts of one bar, 0 (x < 10) and 1 (x >= 10), sliding along y by a voxel a frame;
    each frame's labels cut at 10 + a jitter of -1, 0 or +1 voxels (probability 1/4, 1/2, 1/4).

    Yields (points, true labels, observed labels, poses) per frame.
    """
    rng = np.random.default_rng(seed)
    for t in range(n_frames):
        offset = np.array([0, t, 0])
        points = bar(offset)
        x = np.rint((points[:, 0] - 0.001) / SIZE)
        truth = (x >= 10).astype(np.int64)
        cut = 10 + rng.choice([-1, 0, 0, 1])
        observed = (x >= cut).astype(np.int64)
        origin = offset * SIZE
        poses = {0: (origin, EYE), 1: (origin + np.array([10 * SIZE, 0, 0]), EYE)}
        yield points, truth, observed, poses


def learn(labeller: MotionLabeller, frames: list, *, observed: bool = True) -> None:
    """Feed ``frames`` of :func:`cut_sequence` with their observed (or true) labels."""
    for points, truth, seen, poses in frames:
        labeller.update(points, seen if observed else truth, poses, SIZE)


def test_a_jittering_cut_is_put_back_in_place() -> None:
    labeller = MotionLabeller()
    raw_errors = refined_errors = 0
    for t, (points, truth, observed, poses) in enumerate(cut_sequence()):
        refined = labeller.update(points, observed, poses, SIZE)
        if t >= 6:
            raw_errors += int(np.sum(observed != truth))
            refined_errors += int(np.sum(refined != truth))
    assert raw_errors > 100
    # Frames whose cut is off are mostly outvoted by the earlier ones (80 of 144 left).
    assert refined_errors < 0.6 * raw_errors


def test_without_history_the_labels_pass_through() -> None:
    labeller = MotionLabeller(MotionLabelParams(history_frames=0))
    for points, _, observed, poses in cut_sequence(8):
        np.testing.assert_array_equal(labeller.update(points, observed, poses, SIZE), observed)


def test_a_part_without_a_pose_keeps_its_voxels_unless_a_posed_part_has_votes() -> None:
    """Part 1 has no pose (a tentative track): its voxels have 0 votes, and part 0 takes the
    ones next to it that part 0's motion carries onto its own past voxels."""
    labeller = MotionLabeller()
    frames = list(cut_sequence(6))
    learn(labeller, frames[:5], observed=False)
    points, truth, _, poses = frames[5]
    shifted = truth.copy()
    x = np.rint((points[:, 0] - 0.001) / SIZE)
    shifted[x == 9] = 1  # the column x = 9 given to part 1 this frame
    refined = labeller.update(points, shifted, {0: poses[0]}, SIZE)
    np.testing.assert_array_equal(refined, truth)


def test_the_same_frames_give_the_same_labels() -> None:
    def run() -> list[np.ndarray]:
        labeller = MotionLabeller()
        return [labeller.update(p, o, q, SIZE) for p, _, o, q in cut_sequence(10, seed=3)]

    for a, b in zip(run(), run(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_new_voxel_size_forgets_the_earlier_frames() -> None:
    labeller = MotionLabeller()
    frames = list(cut_sequence(6))
    learn(labeller, frames[:5])
    points, _, observed, poses = frames[5]
    # The same numbers read at another voxel size: no history, so nothing can change.
    np.testing.assert_array_equal(labeller.update(points, observed, poses, 2 * SIZE), observed)


def test_empty_frames_are_taken() -> None:
    labeller = MotionLabeller()
    out = labeller.update(np.zeros((0, 3)), np.zeros(0, np.int64), {}, SIZE)
    assert out.shape == (0,)
    points, _, observed, poses = next(cut_sequence(1))
    np.testing.assert_array_equal(labeller.update(points, observed, poses, SIZE), observed)


@pytest.mark.parametrize(
    ("labels", "size", "needle"),
    [(np.zeros(3, np.int64), SIZE, "one entry per point"), (None, 0.0, "voxel_size")],
)
def test_bad_input_is_named(labels, size, needle) -> None:
    points = bar(np.zeros(3, int))
    labels = np.zeros(len(points), np.int64) if labels is None else labels
    with pytest.raises(ValueError, match=needle):
        MotionLabeller().update(points, labels, {}, size)


@pytest.mark.parametrize(
    ("name", "value"), [("history_frames", -1), ("reach_voxels", 0), ("min_vote_margin", 0)]
)
def test_invalid_parameters_are_named(name, value) -> None:
    with pytest.raises(ValueError, match=name):
        MotionLabelParams(**{name: value})


def test_part_voxels_maps_ellipsoid_ids_to_parts() -> None:
    voxels = LabelledVoxels(7, np.zeros((4, 3)), np.array([5, -1, 2, 5]), SIZE)
    parts = part_voxels(voxels, [2, 5], [30, 31])
    np.testing.assert_array_equal(parts.labels, [31, -1, 30, 31])
    assert (parts.stamp_ns, parts.voxel_size) == (7, SIZE)
    with pytest.raises(ValueError, match=r"ellipsoids \[5\]"):
        part_voxels(voxels, [2], [30])
    with pytest.raises(ValueError, match="one entry per ellipsoid"):
        part_voxels(voxels, [2, 5], [30])


@pytest.mark.parametrize(
    ("history", "margin", "fixed"),
    [(0, 1, False), (1, 1, True), (1, 2, False), (2, 2, True), (3, 3, True), (2, 3, False)],
)
def test_history_frames_counts_the_earlier_frames_that_vote(history, margin, fixed) -> None:
    labeller = MotionLabeller(MotionLabelParams(history_frames=history, min_vote_margin=margin))
    frames = list(cut_sequence(4))
    learn(labeller, frames[:3], observed=False)
    points, truth, _, poses = frames[3]
    moved = truth.copy()
    moved[np.rint((points[:, 0] - 0.001) / SIZE) == 9] = 1  # the cut one voxel early
    refined = labeller.update(points, moved, poses, SIZE)
    np.testing.assert_array_equal(refined, truth if fixed else moved)


def test_a_diverged_pose_votes_for_nothing_and_far_points_are_refused() -> None:
    labeller = MotionLabeller()
    frames = list(cut_sequence(3))
    learn(labeller, frames[:2])
    points, _, observed, poses = frames[2]
    bad = {0: (np.full(3, np.nan), EYE), 1: (np.full(3, 1e9), EYE)}
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(labeller.update(points, observed, bad, SIZE), observed)
    far = points.copy()
    far[-1] = 1e6
    with pytest.raises(ValueError, match="within 1048576 voxels"):
        labeller.update(far, observed, poses, SIZE)


@pytest.mark.parametrize("layout", ["C", "F"])
def test_voxel_points_and_ellipsoid_voxels_go_in_grid_memory_order(layout: str) -> None:
    # A random mask on a grid of three different edges, in either memory layout (the pipeline's
    # grids are Fortran-ordered): the points come x fastest, labelled with the label array at
    # the same voxel.
    rng = np.random.default_rng(3)
    geometry = GridGeometry(origin=np.array([0.1, -0.2, 0.3]), resolution=SIZE, shape=(5, 7, 9))
    occupied = np.asarray(rng.random(geometry.shape) < 0.3, order=layout)
    labels = np.where(occupied, rng.integers(0, 4, geometry.shape), -1).astype(np.int32)
    points, flat = voxel_points(geometry, occupied)
    expected_flat = np.flatnonzero(occupied.ravel(order="F"))
    np.testing.assert_array_equal(flat, expected_flat)
    ijk = np.stack(np.unravel_index(expected_flat, geometry.shape, order="F"), axis=1)
    np.testing.assert_array_equal(points, geometry.centers(ijk).astype(np.float32))
    grid = OccupancyGrid(0, geometry, occupied.astype(np.float32), 0.5)
    voxels = ellipsoid_voxels(DecompositionResult(0, geometry, (), (), labels), grid)
    np.testing.assert_array_equal(voxels.points, points)
    np.testing.assert_array_equal(voxels.labels, labels.ravel(order="F")[expected_flat])
