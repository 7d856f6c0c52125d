"""Known-answer tests of the decomposition quality metrics and the clustering baselines."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vgd_ros.core.decomposition.ellipsoids import ellipsoid_mask
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.evaluation.metrics import (
    adjusted_rand_index,
    coverage,
    empty_ratios,
    frame_metrics,
    gmm_baseline,
    joint_scores,
    kmeans_baseline,
    segmentation_scores,
    union_iou,
)
from vgd_ros.core.types import (
    DecompositionResult,
    Ellipsoid,
    GridGeometry,
    Joint,
    OccupancyGrid,
)

RES = 0.02


def make_grid(mask: np.ndarray) -> OccupancyGrid:
    geometry = GridGeometry(origin=np.array([-0.1, 0.2, 0.0]), resolution=RES, shape=mask.shape)
    return OccupancyGrid(0, geometry, mask.astype(np.float32), 0.5)


def sphere_result(geometry: GridGeometry, center_voxel, radius_voxels: float):
    e = Ellipsoid(
        id=0,
        center=geometry.centers(np.array([center_voxel], float))[0],
        axes=np.eye(3) * radius_voxels * RES,
        n_voxels=0,
        empty_ratio=0.0,
    )
    labels = np.full(geometry.shape, -1, dtype=np.int32)
    return DecompositionResult(0, geometry, (e,), (), labels), e


def test_ari_of_identical_labelings_is_one() -> None:
    a = np.array([0, 0, 1, 1, 2, 2, 2])
    assert adjusted_rand_index(a, a) == 1.0


def test_ari_is_invariant_to_relabeling() -> None:
    rng = np.random.default_rng(3)
    a = rng.integers(0, 4, 200)
    perm = np.array([7, -1, 3, 12])
    assert adjusted_rand_index(a, perm[a]) == pytest.approx(1.0)


def test_ari_of_a_known_contingency_table() -> None:
    # Contingency [[2, 1, 0], [0, 1, 2]]: sum C(n_ij, 2) = 2, rows 3 + 3 = 6, columns 1+1+1 = 3,
    # C(6, 2) = 15, expected 6 * 3 / 15 = 1.2, max 4.5: ARI = 0.8 / 3.3 = 8 / 33.
    truth = np.array([0, 0, 0, 1, 1, 1])
    pred = np.array([0, 0, 1, 1, 2, 2])
    assert adjusted_rand_index(truth, pred) == pytest.approx(8.0 / 33.0)
    assert adjusted_rand_index(pred, truth) == pytest.approx(8.0 / 33.0)


def test_ari_of_independent_labelings_is_near_zero() -> None:
    rng = np.random.default_rng(0)
    assert abs(adjusted_rand_index(rng.integers(0, 5, 5000), rng.integers(0, 5, 5000))) < 0.01


def test_ari_rejects_different_shapes() -> None:
    with pytest.raises(ValueError, match="labels_pred must have the shape"):
        adjusted_rand_index(np.zeros(3), np.zeros(4))


def test_coverage_union_iou_and_empty_ratio_of_a_sphere_plus_a_speck() -> None:
    geometry = GridGeometry(origin=np.zeros(3), resolution=RES, shape=(20, 20, 20))
    result, e = sphere_result(geometry, (8, 8, 8), 4.0)
    inside = ellipsoid_mask(e, geometry)
    n_sphere = int(inside.sum())
    occ = inside.copy()
    occ[18:, 18:, 18:] = True  # 8 voxels far from the sphere
    occ[8, 8, 8] = False  # one empty cell inside the sphere
    grid = OccupancyGrid(0, geometry, occ.astype(np.float32), 0.5)
    assert coverage(result, grid) == pytest.approx((n_sphere - 1) / (n_sphere - 1 + 8))
    assert union_iou(result, grid) == pytest.approx((n_sphere - 1) / (n_sphere + 8))
    np.testing.assert_allclose(empty_ratios(result, grid), [1.0 / n_sphere])


def test_empty_ratio_counts_cells_outside_the_grid_as_empty() -> None:
    geometry = GridGeometry(origin=np.zeros(3), resolution=RES, shape=(10, 10, 10))
    result, e = sphere_result(geometry, (0, 5, 5), 3.0)
    grid = OccupancyGrid(0, geometry, np.ones((10, 10, 10), np.float32), 0.5)
    # Centred on the x = 0 face: the half with x < 0 lies outside the grid.
    n_in = int(ellipsoid_mask(e, geometry).sum())
    n_total = 123  # lattice points of a radius-3 ball centred on a lattice point
    assert empty_ratios(result, grid)[0] == pytest.approx((n_total - n_in) / n_total)


def test_segmentation_counts_over_and_under_segmentation() -> None:
    truth = np.array([0] * 10 + [1] * 6 + [2] * 4 + [-1] * 5)
    # Part 0 split in two segments (10, 11), parts 1 and 2 merged into segment 20, the
    # background labelled anything (not evaluated).
    pred = np.array([10] * 6 + [11] * 4 + [20] * 10 + [10] * 5)
    s = segmentation_scores(pred, truth)
    assert (s.n_parts, s.n_segments) == (3, 3)
    assert s.over_segmentation == 1
    assert s.under_segmentation == 1
    assert s.missed_parts == 0
    # Hungarian: 0-10 (6/10), 1-20 (6/10), 2-11 (0): mean (0.6 + 0.6 + 0) / 3.
    assert s.matched_part_iou == pytest.approx(0.4)
    assert s.ari == pytest.approx(adjusted_rand_index(truth[:20], pred[:20]))


def test_segmentation_counts_missed_parts() -> None:
    truth = np.array([0] * 5 + [1] * 5)
    pred = np.array([3] * 5 + [-1] * 4 + [3])
    s = segmentation_scores(pred, truth)
    assert s.missed_parts == 1
    assert s.under_segmentation == 0
    assert s.matched_part_iou == pytest.approx((5 / 6 + 0.0) / 2)


def test_joint_scores_match_within_the_distance() -> None:
    true = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0]])
    found = np.array([[10, 3, 0], [0.5, 0, 0], [40, 0, 0]])
    s = joint_scores(found, true, max_distance=2.0)
    assert s.n_matched == 1
    assert s.precision == pytest.approx(1 / 3)
    assert s.recall == pytest.approx(1 / 3)
    assert s.mean_error == pytest.approx(0.5)
    s = joint_scores(found, true, max_distance=3.0)
    assert s.n_matched == 2
    assert s.mean_error == pytest.approx(1.75)


def test_joint_scores_prefer_more_matches_over_shorter_ones() -> None:
    # Greedy nearest matching would pair f0-t1 (0.1) and leave t0 unmatched.
    true = np.array([[0.0, 0, 0], [1.5, 0, 0]])
    found = np.array([[1.4, 0, 0], [3.0, 0, 0]])
    assert joint_scores(found, true, max_distance=1.6).n_matched == 2


def test_joint_scores_without_joints_are_nan() -> None:
    s = joint_scores(np.zeros((0, 3)), np.zeros((0, 3)), max_distance=1.0)
    assert np.isnan(s.precision)
    assert np.isnan(s.recall)
    with pytest.raises(ValueError, match=r"max_distance must be >= 0, got -1\.0"):
        joint_scores(np.zeros((0, 3)), np.zeros((0, 3)), max_distance=-1.0)


def two_boxes() -> tuple[OccupancyGrid, np.ndarray]:
    truth = np.full((30, 12, 12), -1)
    truth[2:10, 2:10, 2:10] = 0
    truth[18:28, 3:9, 3:9] = 1
    return make_grid(truth >= 0), truth


@pytest.mark.parametrize("baseline", [kmeans_baseline, gmm_baseline])
def test_baselines_separate_two_boxes(baseline) -> None:
    grid, truth = two_boxes()
    out = baseline(grid, 2, seed=5)
    assert out.n_components == 2
    assert out.elapsed_ms > 0
    assert np.all(out.labels[truth < 0] == -1)
    assert segmentation_scores(out.labels, truth).ari == pytest.approx(1.0)
    again = baseline(grid, 2, seed=5)
    np.testing.assert_array_equal(out.labels, again.labels)


@pytest.mark.parametrize("baseline", [kmeans_baseline, gmm_baseline])
def test_baselines_with_no_component_label_nothing(baseline) -> None:
    grid, _ = two_boxes()
    out = baseline(grid, 0)
    assert out.n_components == 0
    assert np.all(out.labels == -1)
    with pytest.raises(ValueError, match="n_components must be an integer >= 0, got -2"):
        baseline(grid, -2)


def test_frame_metrics_of_a_decomposition_serialise_to_json() -> None:
    grid, truth = two_boxes()
    result = decompose(grid)
    true_joints = np.zeros((0, 3))
    m = frame_metrics(result, grid, truth, true_joints)
    assert m.n_ellipsoids == len(result.ellipsoids) >= 2
    assert m.n_occupied == int(grid.occupied.sum())
    assert 0.0 < m.coverage <= 1.0
    assert m.max_empty_ratio <= 0.3 + 1e-12
    assert m.segmentation is not None
    assert m.segmentation.n_parts == 2
    assert m.joints is not None
    assert m.joints.n_true == 0
    text = json.dumps(m.to_dict(), allow_nan=False)
    back = json.loads(text)
    assert back["joints"]["recall"] is None
    assert back["segmentation"]["n_parts"] == 2
    assert len(back["empty_ratios"]) == m.n_ellipsoids


def test_frame_metrics_joint_recall_and_error_in_voxels() -> None:
    geometry = GridGeometry(origin=np.zeros(3), resolution=RES, shape=(20, 20, 20))
    ells = tuple(
        Ellipsoid(i, geometry.centers(np.array([c], float))[0], np.eye(3) * 3 * RES, 0, 0.0)
        for i, c in enumerate([(5, 10, 10), (13, 10, 10)])
    )
    position = geometry.centers(np.array([[9.0, 10, 10]]))[0]
    joint = Joint(0, 0, 1, position, ells[0].center - position, ells[1].center - position, 9)
    labels = np.full(geometry.shape, -1, dtype=np.int32)
    result = DecompositionResult(0, geometry, ells, (joint,), labels)
    grid = OccupancyGrid(0, geometry, np.zeros(geometry.shape, np.float32), 0.5)
    # One true joint 1.5 voxels away (matched within 2 voxels), one far away.
    true = position + np.array([[0, 1.5 * RES, 0], [0, 0, 8 * RES]])
    m = frame_metrics(result, grid, true_joints=true)
    assert m.joints is not None
    assert m.joints.recall == pytest.approx(0.5)
    assert m.joints.precision == pytest.approx(1.0)
    assert m.joints.mean_error == pytest.approx(1.5)
    assert m.segmentation is None
    strict = frame_metrics(result, grid, true_joints=true, joint_distance_voxels=1.0)
    assert strict.joints is not None
    assert strict.joints.recall == 0.0


def test_frame_metrics_rejects_truth_of_the_wrong_shape() -> None:
    grid, _ = two_boxes()
    with pytest.raises(ValueError, match="truth_labels must have the grid's shape"):
        frame_metrics(decompose(grid), grid, np.zeros((2, 2, 2), int))
