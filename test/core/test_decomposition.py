"""Known-answer and property tests of the Volume Geometric Decomposition (Simas et al. 2013 §5)."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.core.decomposition import label_kernels, narrowing_kernels, refine
from vgd_ros.core.decomposition.adjacency import contacts
from vgd_ros.core.decomposition.ellipsoids import (
    correct_axes,
    ellipsoid_empty_ratio,
    ellipsoid_mask,
    fit_ellipsoid,
)
from vgd_ros.core.decomposition.vgd import (
    DecompositionParams,
    _Decomposer,
    decompose,
    find_joints,
)
from vgd_ros.core.evaluation.metrics import adjusted_rand_index, coverage
from vgd_ros.core.fusion.occupancy import OccupancyFusion, grid_from_bounds
from vgd_ros.core.ingest.silhouettes import IMAGE_KIND_SILHOUETTES, IngestStage
from vgd_ros.core.synthetic.labels import ground_truth_labels
from vgd_ros.core.synthetic.render import Renderer
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.core.synthetic.scenes import build_scene
from vgd_ros.core.types import Ellipsoid, GridGeometry, OccupancyGrid

RES = 0.01  # metres per voxel in every test grid
# The paper's steps a-d alone, without the passes after them (moved cuts, branches, narrowings,
# slivers).
STEPS_ONLY = {
    "move_cuts": False,
    "split_branches": False,
    "split_narrowings": False,
    "absorb_voxels": 0,
}


def make_grid(mask: np.ndarray, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    geometry = GridGeometry(origin=np.asarray(origin, float), resolution=RES, shape=mask.shape)
    return OccupancyGrid(
        stamp_ns=7, geometry=geometry, probability=mask.astype(np.float32), threshold=0.5
    )


def solid_ellipsoid(shape, center, semi, rotation) -> np.ndarray:
    """Voxels whose centre lies in the ellipsoid; ``rotation`` columns are the axes (voxels)."""
    idx = np.indices(shape).reshape(3, -1).T - np.asarray(center, float)
    q = (((idx @ rotation) / np.asarray(semi, float)) ** 2).sum(axis=1)
    return (q <= 1.0).reshape(shape)


def capsule(shape, a, b, radius) -> np.ndarray:
    """Voxels within ``radius`` of the segment a-b (voxel units)."""
    p = np.indices(shape).reshape(3, -1).T.astype(float)
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return (np.linalg.norm(p - (a + t[:, None] * ab), axis=1) <= radius).reshape(shape)


def check_invariants(result, grid, params: DecompositionParams) -> None:
    occ = grid.occupied
    labels = result.labels
    assert labels.shape == occ.shape
    assert labels.dtype == np.int32
    assert np.all(labels[~occ] == -1), "an empty voxel was assigned"
    counts = np.bincount(labels[labels >= 0], minlength=len(result.ellipsoids))
    for e in result.ellipsoids:
        assert e.n_voxels == counts[e.id] >= params.min_voxels
        # The stored ratio is the one the world geometry gives.
        assert ellipsoid_empty_ratio(e, occ, grid.geometry) == pytest.approx(e.empty_ratio)
        # The validity criterion of step c holds for every published ellipsoid, moved cuts too.
        assert e.empty_ratio <= params.max_empty_ratio + 1e-12
        if not (
            params.move_cuts
            or params.split_branches
            or params.split_narrowings
            or params.absorb_voxels
        ):
            # An ellipsoid's voxels are the ones it encloses (a refit after the passes that
            # follow step d need not enclose them all).
            assert np.all(ellipsoid_mask(e, grid.geometry)[labels == e.id])
        assert np.linalg.det(e.rotation) == pytest.approx(1.0)
        assert np.all(np.diff(e.semi_axes) <= 1e-12), "semi-axes not longest first"
    for j in result.joints:
        assert j.ellipsoid_a < j.ellipsoid_b
        assert j.n_contacts >= 1
    # The joints are those of the public helper on the returned labels.
    again = find_joints(labels, result.ellipsoids, grid.geometry, params.connectivity)
    assert [(j.ellipsoid_a, j.ellipsoid_b, j.n_contacts) for j in again] == [
        (j.ellipsoid_a, j.ellipsoid_b, j.n_contacts) for j in result.joints
    ]
    for a, b in zip(again, result.joints, strict=True):
        np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_solid_ellipsoid_gives_its_axes_back(seed: int) -> None:
    rotation = Rotation.random(random_state=seed).as_matrix()
    semi = np.array([14.0, 8.0, 5.0])
    center = np.array([23.3, 24.1, 24.6])
    grid = make_grid(solid_ellipsoid((48, 48, 48), center, semi, rotation))
    result = decompose(grid)
    assert len(result.ellipsoids) == 1
    e = result.ellipsoids[0]
    for k in range(3):
        cos = abs(e.rotation[:, k] @ rotation[:, k])
        assert np.degrees(np.arccos(min(cos, 1.0))) < 3.0
    np.testing.assert_allclose(e.semi_axes / RES, semi, atol=1.0)
    np.testing.assert_allclose(e.center / RES, center, atol=0.5)
    assert e.n_voxels == int(grid.occupied.sum())
    assert result.joints == ()
    check_invariants(result, grid, DecompositionParams())


def test_two_touching_ellipsoids_give_two_parts_and_one_joint() -> None:
    # A thick body (x in 4..24) and a thin limb (x in 23..47) overlapping around x = 23.5: one
    # ellipsoid over both would be mostly empty. Up to 0.3 of an ellipsoid may be empty, so the
    # body's ellipsoid may take the limb's first few voxels: the joint is within a limb
    # diameter of the contact.
    shape = (64, 32, 32)
    eye = np.eye(3)
    mask = solid_ellipsoid(shape, (14, 16, 16), (10, 7, 7), eye) | solid_ellipsoid(
        shape, (35, 16, 16), (12, 3, 3), eye
    )
    grid = make_grid(mask)
    result = decompose(grid)
    check_invariants(result, grid, DecompositionParams())
    assert len(result.ellipsoids) == 2
    assert len(result.joints) == 1
    joint = result.joints[0]
    np.testing.assert_allclose(joint.position / RES, (23.5, 16.0, 16.0), atol=6.0)
    np.testing.assert_allclose(joint.position[1:] / RES, (16.0, 16.0), atol=0.5)
    a, b = result.ellipsoids
    np.testing.assert_allclose(joint.position + joint.v1, a.center)
    np.testing.assert_allclose(joint.position + joint.v2, b.center)
    assert a.center[0] < joint.position[0] < b.center[0]
    assert {e.group for e in result.ellipsoids} == {0}


def neck_mask() -> np.ndarray:
    """Two thick cylinders (radius 5, x 4..18 and 24..43) joined by a neck of radius 2."""
    shape = (48, 24, 24)
    return (
        capsule(shape, (4, 12, 12), (18, 12, 12), 5.0)
        | capsule(shape, (18, 12, 12), (24, 12, 12), 2.0)
        | capsule(shape, (24, 12, 12), (43, 12, 12), 5.0)
    )


def axis_labels(result) -> np.ndarray:
    """The labels along the cylinders' axis (y = z = 12)."""
    return result.labels[:, 12, 12]


def test_expansion_alone_runs_through_the_neck() -> None:
    # The premise of the next test: the first ellipsoid, seeded in the middle, takes both
    # sides of the neck; its cuts lie at the cylinders' rounded ends.
    result = decompose(make_grid(neck_mask()), DecompositionParams(**STEPS_ONLY))
    line = axis_labels(result)
    assert line[10] == line[21] == line[30] >= 0


@pytest.mark.parametrize("connectivity", [26, 18])
def test_moved_cut_splits_two_cylinders_at_their_neck(connectivity: int) -> None:
    grid = make_grid(neck_mask())
    params = DecompositionParams(connectivity=connectivity)
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    line = axis_labels(result)
    left, right = line[8], line[30]
    assert min(left, right) >= 0
    assert left != right
    # Along the axis the left cylinder is one ellipsoid up to the neck (x 18..24), the right
    # one after it: the end caps' ellipsoids are the ones the moved cuts grew.
    switch = 8 + np.flatnonzero(line[8:] == right)[0]
    assert 19 <= switch <= 23
    assert np.all(line[8:switch] == left)
    assert np.all(line[switch:31] == right)
    assert any({j.ellipsoid_a, j.ellipsoid_b} == {left, right} for j in result.joints)


def test_two_separate_balls_are_two_groups_without_joint() -> None:
    shape = (48, 24, 24)
    eye = np.eye(3)
    mask = solid_ellipsoid(shape, (10, 12, 12), (6, 6, 6), eye) | solid_ellipsoid(
        shape, (34, 12, 12), (7, 7, 7), eye
    )
    grid = make_grid(mask)
    result = decompose(grid)
    check_invariants(result, grid, DecompositionParams())
    assert len(result.ellipsoids) == 2
    assert result.joints == ()
    assert sorted(e.group for e in result.ellipsoids) == [0, 1]
    centers = sorted(e.center[0] / RES for e in result.ellipsoids)
    np.testing.assert_allclose(centers, [10.0, 34.0], atol=0.5)


def test_specks_under_min_voxels_are_discarded() -> None:
    mask = np.zeros((30, 30, 30), dtype=bool)
    for x, y, z in [(2, 2, 2), (10, 20, 5), (20, 8, 22), (25, 25, 25)]:
        mask[x : x + 2, y : y + 2, z : z + 3] = True  # 12 voxels
    result = decompose(make_grid(mask), DecompositionParams(min_voxels=13))
    assert result.ellipsoids == ()
    assert np.all(result.labels == -1)
    # The same specks are accepted when the minimum allows them.
    small = decompose(make_grid(mask), DecompositionParams(min_voxels=12))
    assert len(small.ellipsoids) == 4


def test_empty_grid_gives_empty_result() -> None:
    grid = make_grid(np.zeros((8, 9, 10), dtype=bool))
    result = decompose(grid)
    assert result.ellipsoids == ()
    assert result.joints == ()
    assert result.labels.shape == (8, 9, 10)
    assert np.all(result.labels == -1)
    assert result.stamp_ns == 7
    assert result.geometry is grid.geometry


def test_full_grid_is_decomposed_from_its_centre() -> None:
    grid = make_grid(np.ones((13, 13, 13), dtype=bool))
    # The expansion's stop at the grid's border; the passes after step d refit the ellipsoid.
    params = DecompositionParams(**STEPS_ONLY)
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    # Flat histograms: the "middle" tie-break seeds the first ellipsoid at the centre, and cells
    # outside the grid count as empty, so it stays inscribed in the grid.
    first = result.ellipsoids[0]
    np.testing.assert_allclose(first.center / RES, (6.0, 6.0, 6.0), atol=1.0)
    assert first.semi_axes.max() / RES <= 7.0
    assert (result.labels >= 0).mean() > 0.9


def test_translation_by_whole_voxels_shifts_the_result_exactly() -> None:
    shape = (40, 40, 40)
    mask = capsule(shape, (8, 10, 10), (25, 14, 12), 4.0) | capsule(
        shape, (25, 14, 12), (28, 28, 16), 3.0
    )
    shift = np.array([5, -3, 7])
    moved = np.roll(mask, shift, axis=(0, 1, 2))
    assert moved.sum() == mask.sum()  # nothing wrapped around
    r0 = decompose(make_grid(mask, origin=(0.1, -0.2, 0.3)))
    r1 = decompose(make_grid(moved, origin=(0.1, -0.2, 0.3)))
    assert len(r0.ellipsoids) == len(r1.ellipsoids) >= 2
    for a, b in zip(r0.ellipsoids, r1.ellipsoids, strict=True):
        np.testing.assert_allclose(b.center - a.center, shift * RES, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a.axes, b.axes)
        assert (a.n_voxels, a.empty_ratio) == (b.n_voxels, b.empty_ratio)
    np.testing.assert_array_equal(np.roll(r0.labels, shift, axis=(0, 1, 2)), r1.labels)
    assert len(r0.joints) == len(r1.joints)


def test_decomposition_is_deterministic() -> None:
    grid = make_grid(human_mask((48, 32, 64)))
    r0, r1 = decompose(grid), decompose(grid)
    np.testing.assert_array_equal(r0.labels, r1.labels)
    for a, b in zip(r0.ellipsoids, r1.ellipsoids, strict=True):
        np.testing.assert_array_equal(a.center, b.center)
        np.testing.assert_array_equal(a.axes, b.axes)
    assert [j.position.tolist() for j in r0.joints] == [j.position.tolist() for j in r1.joints]


def test_correct_axes_three_short_gives_minimal_sphere() -> None:
    dirs, lengths = correct_axes(np.eye(3)[[2, 0, 1]], np.array([0.3, 0.2, 0.1]), 0.5)
    np.testing.assert_array_equal(dirs, np.eye(3))
    np.testing.assert_array_equal(lengths, [0.5, 0.5, 0.5])


def test_correct_axes_two_short_completes_an_orthonormal_frame() -> None:
    a = np.array([1.0, 2.0, 2.0]) / 3.0
    noisy = np.stack([a, [0.6, 0.0, 0.8], [0.0, 1.0, 0.0]])  # last two are not orthogonal to a
    dirs, lengths = correct_axes(noisy, np.array([6.0, 0.2, 0.1]), 0.5)
    np.testing.assert_allclose(dirs[0], a)
    np.testing.assert_allclose(dirs @ dirs.T, np.eye(3), atol=1e-12)
    # B = A x n with n the world axis least collinear with A (x here), C = A x B.
    np.testing.assert_allclose(
        dirs[1], np.cross(a, [1.0, 0, 0]) / np.linalg.norm(np.cross(a, [1.0, 0, 0]))
    )
    np.testing.assert_allclose(dirs[2], np.cross(dirs[0], dirs[1]))
    np.testing.assert_array_equal(lengths, [6.0, 0.5, 0.5])


def test_correct_axes_one_short_takes_the_cross_product() -> None:
    rot = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix().T
    wrong_c = np.array([rot[0], rot[1], [0.0, 0.0, 1.0]])
    dirs, lengths = correct_axes(wrong_c, np.array([6.0, 3.0, 0.0]), 0.5)
    np.testing.assert_allclose(np.abs(dirs[:2] @ rot[:2].T), np.eye(2), atol=1e-12)
    np.testing.assert_allclose(dirs[2], np.cross(dirs[0], dirs[1]))
    np.testing.assert_array_equal(lengths, [6.0, 3.0, 0.5])


def test_fit_of_a_single_voxel_layer_has_half_voxel_thickness() -> None:
    x, y = np.meshgrid(np.arange(9), np.arange(5), indexing="ij")
    plate = np.stack([x.ravel(), y.ravel(), np.full(x.size, 3)], axis=1) + 100.0
    center, dirs, semi = fit_ellipsoid(plate, DecompositionParams())
    np.testing.assert_allclose(center, (104.0, 102.0, 103.0))
    np.testing.assert_allclose(semi, (4.5, 2.5, 0.5))
    np.testing.assert_allclose(np.abs(dirs), np.eye(3), atol=1e-12)


def test_find_joints_counts_contacts_and_averages_midpoints() -> None:
    labels = np.full((4, 2, 1), -1, dtype=np.int32)
    labels[:2] = 0
    labels[2:] = 1
    geometry = GridGeometry(origin=np.zeros(3), resolution=RES, shape=labels.shape)
    ells = tuple(
        Ellipsoid(i, np.array([c, 0.005, 0.0]), np.eye(3) * RES, 4, 0.0)
        for i, c in enumerate((0.005, 0.025))
    )
    (j26,) = find_joints(labels, ells, geometry, 26)
    assert j26.n_contacts == 4  # two face pairs and two diagonal pairs
    np.testing.assert_allclose(j26.position, (0.015, 0.005, 0.0))
    np.testing.assert_allclose(j26.v1, (-0.01, 0.0, 0.0))
    (j6,) = find_joints(labels, ells, geometry, 6)
    assert j6.n_contacts == 2


def human_mask(shape) -> np.ndarray:
    """A capsule human lying in the grid (voxels): torso, head, two-segment arms and legs."""
    nx, ny, _ = shape
    cx, cy = nx / 2, ny / 2
    parts = [
        ((cx, cy, 30), (cx, cy, 44), 6.0),  # torso
        ((cx, cy, 52), (cx, cy, 53), 4.0),  # head
        ((cx + 7, cy, 44), (cx + 14, cy, 37), 2.0),  # upper arms
        ((cx + 14, cy, 37), (cx + 18, cy + 3, 31), 1.8),  # forearms
        ((cx - 7, cy, 44), (cx - 14, cy, 47), 2.0),
        ((cx - 14, cy, 47), (cx - 20, cy, 52), 1.8),
        ((cx + 3, cy, 28), (cx + 5, cy + 2, 16), 3.0),  # thighs
        ((cx + 5, cy + 2, 16), (cx + 5, cy, 3), 2.4),  # shins
        ((cx - 3, cy, 28), (cx - 6, cy - 2, 16), 3.0),
        ((cx - 6, cy - 2, 16), (cx - 6, cy, 3), 2.4),
    ]
    mask = np.zeros(shape, dtype=bool)
    for a, b, r in parts:
        mask |= capsule(shape, a, b, r)
    return mask


def test_articulated_human_is_covered_by_several_jointed_ellipsoids() -> None:
    grid = make_grid(human_mask((48, 32, 64)))
    params = DecompositionParams()
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert coverage(result, grid) >= 0.95
    assert len(result.ellipsoids) >= 6
    assert len(result.joints) >= 5
    assert {e.group for e in result.ellipsoids} == {0}


@pytest.mark.parametrize("time_s", [0.0, 0.4, 0.8])
def test_dancer_scene_is_covered(time_s: float) -> None:
    # The dancer of the synthetic capture, voxelised exactly from its ground truth (no cameras,
    # so the test measures the decomposition, not the visual hull's surplus) over the default
    # 2 m capture volume at 96³ (2.1 cm voxels), where the hands hold 35-45 voxels (10-14 at
    # the 64³ default).
    scene = build_scene("dancer")
    geometry = grid_from_bounds((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 2.0 / 96)
    truth = ground_truth_labels(scene.ground_truth(time_s, stamp_ns=0), geometry)
    grid = OccupancyGrid(0, geometry, (truth >= 0).astype(np.float32), 0.5)
    params = DecompositionParams()
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert coverage(result, grid) >= 0.95
    # 15 true parts. Mean-centred ellipsoids leave the tail of a lopsided voxel set free, and
    # it seeds slivers of 10-20 voxels (22-36 ellipsoids over these frames): the bound guards
    # against wholesale fragmentation, the ARI (0.71-0.81 here, 0.67-0.75 without move_cuts)
    # against slivers that cut parts.
    assert 15 <= len(result.ellipsoids) <= 40
    occ = grid.occupied
    assert adjusted_rand_index(truth[occ], result.labels[occ]) >= 0.6
    assert {e.group for e in result.ellipsoids} == {0}


def fused_frame(scene_name: str, time_s: float):
    """The grid of ``scene_name`` at ``time_s`` seen through exact silhouettes at 160×120 by the
    default 8-camera ring, fused with the default config, and its true part labels."""
    config = load_config()
    scene = build_scene(scene_name)
    rig = camera_ring(8, size=(160, 120), center=scene.center, radius=scene.radius)
    renderer = Renderer(rig, textured_background=False)
    ingest = IngestStage(rig, config.ingest.ingest, image_kind=IMAGE_KIND_SILHOUETTES)
    truth_frame = scene.ground_truth(time_s, stamp_ns=1)
    sets = []
    for index, camera in enumerate(rig.cameras):
        _, part_ids = renderer.render(index, truth_frame)
        sets += ingest.add_image(camera.name, 1, ((part_ids >= 0) * 255).astype(np.uint8))
    assert len(sets) == 1
    grid = OccupancyFusion(rig, config.fusion.geometry(), config.fusion.fusion).update(sets[0])
    names = {p.id: p.name for p in truth_frame.parts}
    return grid, ground_truth_labels(truth_frame, grid.geometry), names


def test_fused_dancer_grid_is_covered() -> None:
    # The dancer seen by the default 8-camera ring through the real ingest and fusion stages
    # with the default config (64³, 3.1 cm voxels), from exact silhouettes rendered at 160×120
    # so the test stays fast; the grid is the visual hull, a little larger than the true volume.
    # The defaults of the fat-grid tuning (centre on the extent, min_voxels 15) cover 0.93 of it;
    # branches handed to an ellipsoid that cannot enclose them (branch_enclosed_share 0) 0.925
    # before the cuts at narrowings.
    grid, truth, _ = fused_frame("dancer", 0.0)
    params = load_config().decomposition.decomposition
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert coverage(result, grid) >= 0.95
    assert 15 <= len(result.ellipsoids) <= 40
    inside = grid.occupied & (truth >= 0)
    assert adjusted_rand_index(truth[inside], result.labels[inside]) >= 0.6


def test_the_standing_figures_torso_and_pelvis_are_cut_apart_at_the_waist() -> None:
    # Upright, the growth of step c takes torso and pelvis (and more) as one ellipsoid: the
    # empty ratio does not rise at the waist. The cut at the narrowing parts them. At 0.8 s; at
    # 0.0-0.5 s this coarse hull's pelvis and thigh tops are as narrow as its waist (a step of
    # the profile from about 50 to 85 voxels a slice, no neck), and they stay one ellipsoid.
    grid, truth, names = fused_frame("standing", 0.8)
    ids = {name: part for part, name in names.items()}
    params = load_config().decomposition.decomposition

    def majority(labels: np.ndarray, part: int) -> int:
        held = labels[(truth == part) & (labels >= 0)]
        return int(np.bincount(held).argmax())

    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert majority(result.labels, ids["torso"]) != majority(result.labels, ids["pelvis"])
    without = decompose(grid, dataclasses.replace(params, split_narrowings=False))
    assert majority(without.labels, ids["torso"]) == majority(without.labels, ids["pelvis"])


@pytest.mark.parametrize(
    ("scene_name", "profile"),
    [
        ("dancer", "vgd.yaml"),
        ("protocol", "vgd.yaml"),
        ("dog_man", "vgd.yaml"),
        ("child_ball", "vgd.yaml"),
        ("standing", "vgd.yaml"),
        ("dancer", "vgd_fine.yaml"),
    ],
)
def test_every_ellipsoid_of_the_scenes_keeps_the_validity_criterion(scene_name, profile):
    # Fused grids of each scene at three moments (exact silhouettes at 160×120, the bundled
    # profile's grid): every published ellipsoid, cuts moved, within max_empty_ratio as vgd eval
    # measures it (a refit after a moved cut broke it: 0.38-0.48 on the dancer before).
    from vgd_ros.core.evaluation.metrics import empty_ratios

    config = load_config(DEFAULT_CONFIG.with_name(profile))
    scene = build_scene(scene_name)
    rig = camera_ring(8, size=(160, 120), center=scene.center, radius=scene.radius)
    renderer = Renderer(rig, textured_background=False)
    params = config.decomposition.decomposition
    for k, time_s in enumerate((0.2, 0.6, 1.0)):
        ingest = IngestStage(rig, config.ingest.ingest, image_kind=IMAGE_KIND_SILHOUETTES)
        frame = scene.ground_truth(time_s, stamp_ns=k + 1)
        sets = []
        for index, camera in enumerate(rig.cameras):
            _, part_ids = renderer.render(index, frame)
            sets += ingest.add_image(camera.name, k + 1, ((part_ids >= 0) * 255).astype(np.uint8))
        grid = OccupancyFusion(rig, config.fusion.geometry(), config.fusion.fusion).update(sets[0])
        result = decompose(grid, params)
        check_invariants(result, grid, params)
        assert np.all(empty_ratios(result, grid) <= params.max_empty_ratio + 1e-12)


def test_a_branch_split_that_leaves_its_ellipsoid_too_empty_is_undone():
    # The fused grid of a hard capture (dog_man, 320x240, noise 5, one background frame): taking
    # a branch off an oblique limb left a thin rest whose refit, even shrunk, was 0.58 empty.
    from vgd_ros.core.evaluation.metrics import empty_ratios

    stored = np.load(Path(__file__).parents[1] / "data" / "oblique_branch_grid.npz")
    shape = tuple(int(n) for n in stored["shape"])
    occupied = np.unpackbits(stored["bits"])[: math.prod(shape)].reshape(shape).astype(bool)
    padded = np.pad(occupied, 1)
    geometry = GridGeometry(
        origin=np.zeros(3), resolution=float(stored["resolution"]), shape=padded.shape
    )
    grid = OccupancyGrid(0, geometry, padded.astype(np.float32), threshold=0.5)
    params = load_config().decomposition.decomposition
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert np.all(empty_ratios(result, grid) <= params.max_empty_ratio + 1e-12)


@pytest.mark.parametrize("move_cuts", [False, True])
@pytest.mark.parametrize("connectivity", [6, 18])
def test_other_connectivities_keep_the_invariants(connectivity: int, move_cuts: bool) -> None:
    grid = make_grid(human_mask((48, 32, 64)))
    params = DecompositionParams(connectivity=connectivity, move_cuts=move_cuts)
    result = decompose(grid, params)
    check_invariants(result, grid, params)
    assert len(result.ellipsoids) >= 6


@st.composite
def blobs(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    shape = (24, 24, 24)
    mask = np.zeros(shape, dtype=bool)
    for _ in range(int(rng.integers(1, 5))):
        rot = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        mask |= solid_ellipsoid(shape, rng.uniform(4, 20, 3), rng.uniform(1.0, 7.0, 3), rot)
    mask |= rng.random(shape) < 0.01  # isolated noise voxels
    return mask


@settings(
    max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@pytest.mark.parametrize("move_cuts", [False, True])
@given(mask=blobs())
def test_random_blobs_keep_the_invariants(mask: np.ndarray, move_cuts: bool) -> None:
    grid = make_grid(mask)
    params = DecompositionParams(move_cuts=move_cuts)
    check_invariants(decompose(grid, params), grid, params)


def numpy_pair_loop(xyz, lab, pairs, middle_semi, params):
    """The numpy pair loop of move_cuts that the kernel replaced, kept as the reference."""
    lab = lab.copy()
    order = np.argsort(lab, kind="stable")
    members = np.split(order, np.cumsum(np.bincount(lab, minlength=len(middle_semi)))[:-1])
    changed = np.zeros(len(middle_semi), dtype=bool)
    for a, b in pairs:
        ca, cb = xyz[members[a]].mean(axis=0), xyz[members[b]].mean(axis=0)
        d = cb - ca
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        n_slices = math.floor(length)
        if n_slices < 3:
            continue
        axis = d / length
        sel = np.sort(np.concatenate([members[a], members[b]]))
        rel = xyz[sel] - ca
        t = rel[:, 0] * axis[0] + rel[:, 1] * axis[1] + rel[:, 2] * axis[2]
        off = rel - t[:, None] * axis
        radial2 = off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1] + off[:, 2] * off[:, 2]
        radius = params.cut_radius_scale * min(middle_semi[a], middle_semi[b])
        near = (radial2 <= radius * radius) & (t >= 0.0) & (t < n_slices)
        tube = sel[near]
        k = np.floor(t[near]).astype(np.int64)
        count = np.bincount(k, minlength=n_slices)
        m = int(np.argmin(count))
        if m == 0 or m == n_slices - 1:
            continue
        wide = min(count[:m].max(), count[m + 1 :].max())
        if count[m] > (1.0 - params.cut_min_depth) * wide:
            continue
        old = lab[tube]
        new = np.where(k < m, a, np.where(k > m, b, old))
        if not np.any(new != old):
            continue
        gain_a = int(np.count_nonzero(new == a)) - int(np.count_nonzero(old == a))
        if min(len(members[a]) + gain_a, len(members[b]) - gain_a) < params.min_voxels:
            continue
        lab[tube] = new
        members[a], members[b] = sel[lab[sel] == a], sel[lab[sel] == b]
        changed[[a, b]] = True
    return lab, changed


@pytest.mark.parametrize("connectivity", [6, 26])
def test_move_cuts_kernel_matches_the_numpy_loop(connectivity: int) -> None:
    # The compiled pair loop must relabel exactly as the numpy loop (same float expressions in
    # the same order), on random blobs whose decompositions have many touching pairs.
    params = DecompositionParams(connectivity=connectivity)
    n_moved = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        shape = (32, 32, 32)
        mask = np.zeros(shape, dtype=bool)
        for _ in range(int(rng.integers(2, 6))):
            rot = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
            mask |= solid_ellipsoid(shape, rng.uniform(6, 26, 3), rng.uniform(1.5, 10.0, 3), rot)
        dec = _Decomposer(mask, params)
        found = dec.run()
        idx = np.flatnonzero(dec.labels >= 0)
        pairs, _, _ = contacts(dec.labels, idx, dec.shape, connectivity)
        xyz = np.array(np.unravel_index(idx, dec.shape), dtype=float).T
        lab = dec.labels[idx].astype(np.int64)
        middle_semi = np.array([fit[2][1] for _, fit, _, _ in found])
        expected_lab, expected_changed = numpy_pair_loop(xyz, lab, pairs, middle_semi, params)
        changed = label_kernels.move_cuts(
            xyz, lab, pairs, middle_semi, params.cut_radius_scale, params.cut_min_depth, 10
        )
        np.testing.assert_array_equal(lab, expected_lab)
        np.testing.assert_array_equal(changed, expected_changed)
        n_moved += int(changed.sum())
    assert n_moved > 0  # the comparison saw moved cuts, not only untouched labels


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("connectivity", 8, "connectivity must be 6, 18 or 26, got 8"),
        ("min_voxels", 0, "min_voxels must be an integer >= 1, got 0"),
        ("max_empty_ratio", 1.5, "max_empty_ratio must be in [0, 1], got 1.5"),
        ("patience", 0, "patience must be an integer >= 1, got 0"),
        ("sigma_scale", 0.0, "sigma_scale must be finite and > 0, got 0.0"),
        ("sigma_scale", math.inf, "sigma_scale must be finite and > 0, got inf"),
        ("min_semi_axis", -1.0, "min_semi_axis must be in (0, 100] voxels, got -1.0"),
        # Infinite ones ended the process (the kernels sized boxes by floor(inf)).
        ("min_semi_axis", math.inf, "min_semi_axis must be in (0, 100] voxels, got inf"),
        ("extent_padding", -0.1, "extent_padding must be in [0, 100] voxels, got -0.1"),
        ("extent_padding", math.inf, "extent_padding must be in [0, 100] voxels, got inf"),
        ("mode_tie_break", "first", "mode_tie_break must be"),
        ("center", "median", "center must be 'extent' or 'mean', got 'median'"),
        ("cut_radius_scale", 0.0, "cut_radius_scale must be finite and > 0, got 0.0"),
        ("cut_radius_scale", math.nan, "cut_radius_scale must be finite and > 0, got nan"),
        ("cut_min_depth", 1.0, "cut_min_depth must be >= 0 and < 1, got 1.0"),
        ("narrowing_depth", -0.1, "narrowing_depth must be finite and >= 0, got -0.1"),
        ("narrowing_depth", math.nan, "narrowing_depth must be finite and >= 0, got nan"),
        ("narrowing_side_quantile", 1.5, "narrowing_side_quantile must be in [0, 1], got 1.5"),
        ("narrowing_min_voxels", 0, "narrowing_min_voxels must be an integer >= 1, got 0"),
        ("narrowing_min_voxels", 2.5, "narrowing_min_voxels must be an integer >= 1, got 2.5"),
    ],
)
def test_params_reject_bad_values(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        DecompositionParams(**{field: value})


def test_decompose_rejects_a_probability_of_the_wrong_shape() -> None:
    grid = make_grid(np.zeros((4, 4, 4), dtype=bool))
    bad = OccupancyGrid(0, grid.geometry, np.zeros((4, 4, 5), np.float32), 0.5)
    with pytest.raises(ValueError, match=r"grid.probability must have shape"):
        decompose(bad)


@pytest.mark.parametrize(("tie_break", "expected"), [("lowest", 0), ("middle", 4), ("highest", 9)])
def test_mode_tie_break_picks_the_seed_of_a_flat_component(tie_break: str, expected: int) -> None:
    # A 10 x 1 x 1 bar has a flat histogram along x; y and z are constant.
    dec = _Decomposer(
        np.ones((10, 1, 1), dtype=bool), DecompositionParams(mode_tie_break=tie_break)
    )
    _, n_component, seed = label_kernels.next_seed(
        dec.seed_mark, dec.occupied_idx, 0, dec.offs, dec.component_stamp, dec.comp_buffer,
        dec.obj, dec.obj_free, dec.p.min_voxels, dec.shape_arr, dec.tie_break,
    )  # fmt: skip
    assert n_component == 10
    assert np.unravel_index(seed, dec.shape)[0] - dec.pad == expected


def test_a_voxel_exactly_at_a_float64_threshold_is_occupied() -> None:
    geometry = GridGeometry(origin=np.zeros(3), resolution=0.1, shape=(2, 2, 2))
    probability = np.full((2, 2, 2), 0.7, np.float32)
    for threshold in (0.7, np.float32(0.7), np.float64(0.7)):
        assert OccupancyGrid(0, geometry, probability, threshold).occupied.all(), threshold


def test_find_joints_refuses_labels_that_do_not_fit_its_grid() -> None:
    from vgd_ros.core.decomposition.vgd import find_joints

    geometry = GridGeometry(origin=np.zeros(3), resolution=0.1, shape=(3, 3, 3))
    labels = np.zeros((3, 3, 3), np.int32)
    with pytest.raises(ValueError, match=r"labels must be integers of shape .*\(3, 3, 2\)"):
        find_joints(labels[:, :, :2], (), geometry)
    with pytest.raises(ValueError, match=r"got float64 \(3, 3, 3\)"):
        find_joints(labels.astype(float), (), geometry)
    with pytest.raises(ValueError, match="labels name ellipsoid 0, but there are 0"):
        find_joints(labels, (), geometry)


def test_no_accepted_ellipsoid_is_emptier_than_the_threshold_even_a_lone_seed_s() -> None:
    # With min_semi_axis 1.5 the seed's own shape spans its neighbours: on a one-voxel sheet it
    # is mostly empty, and it was accepted when the first expansion failed (ratios 0.5-0.7).
    params = DecompositionParams(min_semi_axis=1.5, min_voxels=5, **STEPS_ONLY)
    for thickness, some in ((1, False), (4, True)):
        mask = np.zeros((24, 24, 10), bool)
        mask[2:22, 2:22, 3 : 3 + thickness] = True
        geometry = GridGeometry(origin=np.zeros(3), resolution=0.05, shape=mask.shape)
        result = decompose(OccupancyGrid(0, geometry, mask.astype(np.float32), 0.5), params)
        assert bool(result.ellipsoids) == some, thickness
        assert all(e.empty_ratio <= params.max_empty_ratio for e in result.ellipsoids)


def test_a_sparse_component_of_noise_is_given_up_after_max_rejections(monkeypatch):
    # A random 20 % fill is one large component where no ellipsoid is valid: the paper's loop
    # searches it again after every rejection (quadratic); max_rejections bounds the searches.
    from vgd_ros.core.decomposition import vgd

    rng = np.random.default_rng(0)
    occupancy = (rng.random((24, 24, 24)) < 0.2).astype(np.float32)
    grid = OccupancyGrid(0, GridGeometry(np.zeros(3), 0.03, (24, 24, 24)), occupancy, 0.5)
    searches = []  # component searches of each decomposition (the stamp counts them)
    original = vgd._Decomposer.run

    def counted(self):
        found = original(self)
        searches.append(int(self.component_stamp[0]))
        return found

    monkeypatch.setattr(vgd._Decomposer, "run", counted)
    bounded = decompose(grid, DecompositionParams(max_rejections=5))
    unbounded = decompose(grid, DecompositionParams(max_rejections=10**9))
    assert searches[0] * 10 < searches[1]
    # What it gives up is noise: at most a stray small ellipsoid the unbounded search finds.
    assert len(bounded.ellipsoids) <= len(unbounded.ellipsoids) <= 1


def hand_labelled(mask: np.ndarray, labels: np.ndarray, params: DecompositionParams):
    """A decomposer over ``mask`` whose labels are ``labels`` (-1 none), with each label's
    ellipsoid fitted to its voxels as the passes after step d refit them."""
    dec = _Decomposer(mask, params)
    dec.labels[:] = np.pad(labels, dec.pad, constant_values=-1).reshape(-1)
    idx = np.flatnonzero(dec.labels >= 0)
    xyz = np.ascontiguousarray(np.array(np.unravel_index(idx, dec.shape), dtype=float).T)
    lab = dec.labels[idx].astype(np.int64)
    return dec, [refine.refit(dec, xyz, lab, e, 0) for e in range(int(labels.max()) + 1)]


def unpadded(dec: _Decomposer) -> np.ndarray:
    inner = tuple(slice(dec.pad, n - dec.pad) for n in dec.shape)
    return dec.labels.reshape(dec.shape)[inner]


def test_split_branches_gives_the_tops_of_both_thighs_back() -> None:
    # A pelvis block with two legs hanging 4 voxels apart; the pelvis ellipsoid took the tops of
    # both thighs, as the greedy expansion does. Sliced across its vertical axis, below the
    # block its voxels fall apart into the two thighs, and the axis runs in the gap between.
    shape = (40, 30, 50)
    pelvis = np.zeros(shape, bool)
    pelvis[8:32, 8:22, 34:44] = True
    left = capsule(shape, (15, 15, 36), (15, 15, 4), 3.0) & ~pelvis
    right = capsule(shape, (25, 15, 36), (25, 15, 4), 3.0) & ~pelvis
    top = np.indices(shape)[2] >= 24
    labels = np.full(shape, -1)
    labels[pelvis | ((left | right) & top)] = 0
    labels[left & ~top] = 1
    labels[right & ~top] = 2
    dec, found = hand_labelled(pelvis | left | right, labels, DecompositionParams())
    out = refine.split_branches(dec, found)
    assert len(out) == 3
    got = unpadded(dec)
    assert np.mean(got[left & top] == 1) > 0.9
    assert np.mean(got[right & top] == 2) > 0.9
    assert np.all(got[pelvis] == 0)


def test_split_branches_leaves_a_solid_ellipsoid_whole() -> None:
    shape = (40, 40, 40)
    rotation = Rotation.random(random_state=3).as_matrix()
    mask = solid_ellipsoid(shape, (20, 20, 20), (15, 8, 5), rotation)
    # At its tips its slices break into rim pieces (branches at branch_min_share 0, none at 0.25),
    # which stay where no other ellipsoid touches them.
    dec, found = hand_labelled(mask, np.where(mask, 0, -1), DecompositionParams())
    out = refine.split_branches(dec, found)
    assert len(out) == 1
    assert out[0][2] == found[0][2] == mask.sum()
    assert np.all(unpadded(dec)[mask] == 0)
    dec, found = hand_labelled(
        mask, np.where(mask, 0, -1), DecompositionParams(branch_min_share=0.25)
    )
    assert refine.split_branches(dec, found) is found


def test_split_narrowings_cuts_a_torso_and_pelvis_at_the_waist() -> None:
    # Two upright solids stacked (a torso on a pelvis) that meet in a waist a third narrower,
    # labelled as one ellipsoid, as the growth of step c takes them: cut at the waist.
    shape = (30, 30, 50)
    torso = solid_ellipsoid(shape, (15, 15, 32), (9, 7, 10), np.eye(3))
    pelvis = solid_ellipsoid(shape, (15, 15, 15), (9, 7, 9), np.eye(3)) & ~torso
    mask = torso | pelvis
    profile = mask.sum(axis=(0, 1))
    waist = 16 + int(np.argmin(profile[16:32]))
    assert profile[waist] < 0.7 * min(profile[16:].max(), profile[:waist].max())  # the premise
    dec, found = hand_labelled(mask, np.where(mask, 0, -1), DecompositionParams())
    out = refine.split_narrowings(dec, found)
    assert len(out) == 2
    got = unpadded(dec)
    assert np.mean(got[torso] == got[15, 15, 36]) > 0.9
    assert np.mean(got[pelvis] == got[15, 15, 12]) > 0.9
    assert got[15, 15, 36] != got[15, 15, 12]
    assert all(fit[3] <= DecompositionParams().max_empty_ratio for fit in out)


def test_split_narrowings_leaves_a_solid_ellipsoid_whole() -> None:
    shape = (40, 40, 40)
    rotation = Rotation.random(random_state=4).as_matrix()
    mask = solid_ellipsoid(shape, (20, 20, 20), (15, 8, 5), rotation)
    dec, found = hand_labelled(mask, np.where(mask, 0, -1), DecompositionParams())
    assert len(refine.split_narrowings(dec, found)) == 1
    assert np.all(unpadded(dec)[mask] == 0)


@pytest.mark.parametrize(
    ("profile", "depth", "min_side", "quantile", "expected"),
    [
        ([5, 10, 10, 6, 10, 10, 5], 0.2, 10, 1.0, 3),  # the neck
        ([5, 10, 10, 9, 10, 10, 5], 0.2, 10, 1.0, None),  # 10 % narrower is no neck at 0.2
        ([5, 10, 10, 9, 10, 10, 5], 0.1, 10, 1.0, 3),
        ([12, 11, 10, 9, 8, 7], 0.2, 1, 1.0, None),  # a taper has no neck
        ([30, 4, 30, 30], 0.2, 35, 1.0, None),  # the lower side holds only 34
        ([10, 4, 10, 5, 10], 0.2, 1, 1.0, 1),  # the deeper neck of two
        # A lone wide slice on each side (a shoulder row with the arms) makes a dip of 6 % a
        # neck against the widest slices, not at the 0.75 quantile.
        ([16, 60, 16, 16, 16, 16, 15, 16, 16, 16, 16, 60, 16], 0.1, 1, 1.0, 6),
        ([16, 60, 16, 16, 16, 16, 15, 16, 16, 16, 16, 60, 16], 0.1, 1, 0.75, None),
    ],
)
def test_narrowest_slice(profile, depth, min_side, quantile, expected) -> None:
    assert refine._narrowest_slice(np.array(profile), depth, min_side, quantile) == expected


@pytest.mark.parametrize("q", [0.0, 0.5, 0.75, 1.0])
def test_prefix_quantiles_are_numpys(q) -> None:
    values = np.random.default_rng(0).integers(0, 80, 23).astype(float)
    expected = [np.quantile(values[: k + 1], q) for k in range(len(values))]
    np.testing.assert_allclose(
        narrowing_kernels.prefix_quantiles(values, q), expected, rtol=0, atol=1e-12
    )


def test_absorb_slivers_merges_a_slice_into_its_neighbour_and_keeps_the_coverage() -> None:
    # A rod cut two voxels before its end: the end piece (a sliver of under 30 voxels) joins
    # the rod, whose refit encloses it.
    shape = (40, 16, 16)
    rod = capsule(shape, (4, 8, 8), (34, 8, 8), 2.5)
    labels = np.where(rod, 0, -1)
    labels[rod & (np.indices(shape)[0] >= 36)] = 1
    assert 0 < np.sum(labels == 1) < 30
    dec, found = hand_labelled(rod, labels, DecompositionParams())
    out = refine.absorb_slivers(dec, found)
    assert len(out) == 1
    assert np.all(unpadded(dec)[rod] == 0)
    assert out[0][2] == rod.sum()
    center, dirs, semi = out[0][1]
    xyz = np.argwhere(np.pad(rod, dec.pad))
    assert np.all(((((xyz - center) @ dirs.T) / semi) ** 2).sum(axis=1) <= 1 + 1e-9)


def test_absorb_slivers_keeps_a_small_part_no_union_can_hold() -> None:
    # A small cube on the side of a thin rod: rod and cube together are far emptier than 0.3,
    # so the cube stays an ellipsoid of its own.
    shape = (40, 24, 16)
    rod = capsule(shape, (4, 8, 8), (34, 8, 8), 1.5)
    cube = np.zeros(shape, bool)
    cube[18:21, 10:13, 7:10] = True
    cube &= ~rod
    labels = np.where(rod, 0, -1)
    labels[cube] = 1
    dec, found = hand_labelled(rod | cube, labels, DecompositionParams())
    assert len(refine.absorb_slivers(dec, found)) == 2


@pytest.mark.parametrize("own", [False, True])
def test_a_branch_no_neighbour_takes_stays_or_becomes_an_ellipsoid(own: bool) -> None:
    # One ellipsoid over a block and both legs under it: the legs are branches, and no other
    # ellipsoid touches them.
    shape = (40, 30, 50)
    block = np.zeros(shape, bool)
    block[8:32, 8:22, 34:44] = True
    legs = capsule(shape, (15, 15, 36), (15, 15, 14), 3.0)
    legs |= capsule(shape, (25, 15, 36), (25, 15, 14), 3.0)
    legs &= ~block
    mask = block | legs
    params = DecompositionParams(branch_new_ellipsoids=own)
    dec, found = hand_labelled(mask, np.where(mask, 0, -1), params)
    out = refine.split_branches(dec, found)
    got = unpadded(dec)
    if not own:
        assert len(out) == 1
        assert np.all(got[mask] == 0)
        return
    assert len(out) >= 3  # the block and a piece of each leg
    assert np.all(got[block] == 0)
    assert np.mean(got[legs] > 0) > 0.5
    for _, _, n_voxels, ratio in out[1:]:
        assert n_voxels >= params.min_voxels
        assert ratio <= params.max_empty_ratio
