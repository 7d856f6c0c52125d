"""Sequence metrics on small hand-computed cases."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from vgd_ros.core.evaluation.sequence_metrics import (
    PartMapping,
    articulated_groups,
    edge_precision_recall,
    holding_parts,
    identity_switches,
    joint_centre_errors,
    joint_motion_range,
    majority_mapping,
    tree_edit_distance,
    tree_edit_distance_floor,
)
from vgd_ros.core.synthetic.scenes import build_scene


def test_identity_switches_count_changes_of_the_matched_part() -> None:
    # True part 0: model 5, 5, (absent), 7, 7 → one switch; true part 1: 6, 6, 6, 5, 6 → two.
    true_ids = [[0, 1], [1, 0], [1], [0, 1], [1, 0, -1]]
    model_ids = [[5, 6], [6, 5], [6], [7, 5], [6, 7, 9]]
    assert identity_switches(true_ids, model_ids) == {0: 1, 1: 2}


def test_identity_switches_use_the_weighted_majority() -> None:
    # Frame 0: true 0 is split over model 1 (weight 3) and 2 (weight 1) → 1;
    # frame 1: weights reversed → 2: one switch.
    true_ids = [[0, 0], [0, 0]]
    model_ids = [[1, 2], [1, 2]]
    weights = [[3, 1], [1, 3]]
    assert identity_switches(true_ids, model_ids, weights=weights) == {0: 1}
    assert identity_switches(true_ids, model_ids) == {0: 0}  # tie → smallest id both frames


def test_holding_parts_give_each_true_part_the_model_part_of_most_voxels() -> None:
    truth = np.array([0, 0, 0, 1, 1, -1, 2])
    model = np.array([5, 5, 7, 7, 7, 9, -1])
    # true part 2 has only an unlabelled voxel; the voxel of no true part counts for nothing
    assert holding_parts(truth, model) == {0: 5, 1: 7}
    frames = [holding_parts(truth, model), holding_parts(truth, np.array([5, 7, 7, 7, 7, 9, 3]))]
    switches = identity_switches([list(f) for f in frames], [list(f.values()) for f in frames])
    assert switches == {0: 1, 1: 0, 2: 0}
    with pytest.raises(ValueError, match="model_labels must have the shape of true_labels"):
        holding_parts(truth, model[:3])


def test_identity_switches_reject_mismatched_lengths() -> None:
    with pytest.raises(ValueError, match="model_ids"):
        identity_switches([[0]], [])


def test_joint_centre_errors_match_hungarian() -> None:
    model = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    truth = np.array([[1.03, 0.0, 0.0], [0.0, 0.04, 0.0]])
    result = joint_centre_errors(model, truth, voxel_size=0.02, max_distance=0.5)
    assert result.pairs == ((0, 1), (1, 0))
    np.testing.assert_allclose(result.errors_m, [0.04, 0.03])
    np.testing.assert_allclose(result.errors_voxels, [2.0, 1.5])
    assert result.mean_m == pytest.approx(0.035)
    assert (result.unmatched_model, result.unmatched_true) == (1, 0)
    with pytest.raises(ValueError, match="voxel_size"):
        joint_centre_errors(model, truth, voxel_size=0.0)


def test_majority_mapping() -> None:
    pred = np.array([7, 7, 7, 8, 8, -1, 9])
    truth = np.array([0, 0, 1, 1, 2, 1, -1])
    # 7: {0: 2, 1: 1} → 0; 8: {1: 1, 2: 1} tie → 1; 9 only on ignored truth → absent.
    assert majority_mapping(pred, truth) == {7: 0, 8: 1}


def test_part_mapping_carries_an_unseen_part_at_its_last_mapping() -> None:
    mapping = PartMapping()
    # Frame 1: parts 7 and 8 seen on true parts 0 and 1.
    assert mapping.update(np.array([7, 7, 8]), np.array([0, 0, 1]), [7, 8]) == {7: 0, 8: 1}
    # Frame 2: 8 unseen but published → its last mapping; 9 was never seen → absent.
    assert mapping.update(np.array([7, 7]), np.array([0, 0]), [7, 8, 9]) == {7: 0, 8: 1}
    # Frame 3: 8 seen on true part 2 → the frame's majority wins.
    assert mapping.update(np.array([8, 8]), np.array([2, 2]), [7, 8]) == {7: 0, 8: 2}
    # A part no longer published is not carried.
    assert mapping.update(np.array([7]), np.array([0]), [7]) == {7: 0}


def test_edge_precision_recall() -> None:
    mapping = {10: 0, 11: 1, 12: 2, 13: 2}
    true_edges = [(0, 1), (1, 2), (2, 3)]
    # (10,11)→(0,1) TP; (12,11)→(1,2) TP; (13,11)→(1,2) duplicate; (12,13) self → FP;
    # (10,99) unmapped → FP. Keys: {(0,1),(1,2)} + 2 invalid = 4 → precision 2/4, recall 2/3.
    scores = edge_precision_recall(
        [(10, 11), (12, 11), (13, 11), (12, 13), (10, 99)], true_edges, mapping
    )
    assert (scores.true_positives, scores.false_positives, scores.false_negatives) == (2, 2, 1)
    assert scores.precision == pytest.approx(0.5)
    assert scores.recall == pytest.approx(2 / 3)
    empty = edge_precision_recall([], [], {})
    assert (empty.precision, empty.recall) == (1.0, 1.0)


def test_tree_edit_distance_proxy() -> None:
    true_nodes, true_edges = [0, 1, 2, 3], [(0, 1), (1, 2), (2, 3)]
    # Perfect model: a bijection carrying the edges → 0.
    ident = {10: 0, 11: 1, 12: 2, 13: 3}
    edges = [(10, 11), (11, 12), (12, 13)]
    assert tree_edit_distance(ident, edges, true_nodes, true_edges, ident) == 0
    # Over-segmented true part 2 (12 and 14 → 2): 1 deletion; unmapped 15: 1 deletion; true
    # part 3 missed: 1 insertion; mapped edges {(0,1),(1,2)} vs true → missing (2,3): 1;
    # extra edge (0,2) from (10,14): 1. Total 5.
    mapping = {10: 0, 11: 1, 12: 2, 14: 2}
    model_nodes = [10, 11, 12, 14, 15]
    model_edges = [(10, 11), (11, 12), (12, 14), (10, 14), (14, 15)]
    assert tree_edit_distance(model_nodes, model_edges, true_nodes, true_edges, mapping) == 5


def _rotation_z(degrees: float) -> np.ndarray:
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_joint_motion_range_is_the_largest_angle_between_two_frames() -> None:
    # -10° to +25°: 35°, though no frame is 35° from the first.
    rotations = [_rotation_z(a) for a in (0.0, -10.0, 25.0, 5.0)]
    assert np.degrees(joint_motion_range(rotations)) == pytest.approx(35.0)
    assert joint_motion_range([_rotation_z(40.0)]) == 0.0
    assert joint_motion_range([np.eye(3)] * 3) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match=r"shape \(n, 3, 3\), got \(2, 3\)"):
        joint_motion_range(np.zeros((2, 3)))


def test_articulated_groups_join_parts_along_joints_that_never_moved() -> None:
    # Chain 0 ← 1 ← 2 ← 3 and a second root 4 ← 5: joints 2 and 3 never moved, 5 moved.
    parents = {0: 0, 1: 0, 2: 1, 3: 2, 4: 4, 5: 4}
    ranges = {1: 0.5, 2: 0.0, 3: 0.01, 5: 0.3}
    assert articulated_groups(parents, ranges, 0.1) == {0: 0, 1: 1, 2: 1, 3: 1, 4: 4, 5: 5}
    assert articulated_groups(parents, ranges, 0.4) == {0: 0, 1: 1, 2: 1, 3: 1, 4: 4, 5: 4}
    assert articulated_groups(parents, ranges, 0.6) == {0: 0, 1: 0, 2: 0, 3: 0, 4: 4, 5: 4}
    assert articulated_groups(parents, ranges, 0.0) == {p: p for p in parents}
    # A joint without a range counts as articulated.
    assert articulated_groups(parents, {}, 1.0) == {p: p for p in parents}


def test_the_dancers_hands_are_rigid_with_its_forearms() -> None:
    # The dancer's wrists never move, every other joint does (ankles least, ~10°).
    scene = build_scene("dancer")
    frames = [scene.ground_truth(i / 30.0, stamp_ns=i) for i in range(36)]
    parents = {p.id: p.parent_id for p in frames[0].parts}
    ranges = {
        pid: joint_motion_range(
            [f.parts[parent].rotation.T @ f.parts[pid].rotation for f in frames]
        )
        for pid, parent in parents.items()
        if parent != pid
    }
    names = {p.id: p.name for p in frames[0].parts}
    groups = articulated_groups(parents, ranges, np.radians(5.0))
    joined = {names[p]: names[g] for p, g in groups.items() if p != g}
    assert joined == {"left_hand": "left_forearm", "right_hand": "right_forearm"}


def test_tree_edit_distance_floor_charges_each_unreached_part_and_its_edges() -> None:
    # 0 - 1 - 2 and 1 - 3: part 1 unreached costs itself and its three edges; part 3 its edge.
    nodes, edges = [0, 1, 2, 3], [(0, 1), (1, 2), (1, 3)]
    assert tree_edit_distance_floor(nodes, edges, [0, 2, 3]) == 4
    assert tree_edit_distance_floor(nodes, edges, [0, 1, 2]) == 2
    assert tree_edit_distance_floor(nodes, edges, [0, 1, 2, 3, 9]) == 0
    # An edge given twice, or both ways, is one edge, as for tree_edit_distance.
    assert tree_edit_distance_floor([0, 1], [(0, 1), (1, 0)], []) == 3
    assert tree_edit_distance([], [], [0, 1], [(0, 1), (1, 0)], {}) == 3


def test_tree_edit_distance_floor_bounds_every_model_of_the_reached_parts() -> None:
    # Every model of three parts, each mapped to a reached part or to none, with every subset
    # of the three possible connections: none scores below the floor, and some score it.
    nodes, edges, reached = [0, 1, 2, 3], [(0, 1), (1, 2), (1, 3)], [0, 2, 3]
    floor = tree_edit_distance_floor(nodes, edges, reached)
    pairs = [(10, 11), (10, 12), (11, 12)]
    scores = []
    for targets in itertools.product([*reached, None], repeat=3):
        mapping = {part: t for part, t in zip((10, 11, 12), targets) if t is not None}
        for mask in itertools.product([False, True], repeat=3):
            model_edges = [pair for pair, keep in zip(pairs, mask) if keep]
            scores.append(tree_edit_distance([10, 11, 12], model_edges, nodes, edges, mapping))
    assert min(scores) == floor == 4
