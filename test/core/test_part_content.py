"""The per-ellipsoid true-part report and the count of ellipsoids bridging unjoined parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vgd_ros.core.evaluation.part_content import part_content

# A pelvis (0) with two thighs (1, 2) hanging from it, as (parent, child) joints.
PELVIS, LEFT, RIGHT = 0, 1, 2
JOINTS = [(PELVIS, LEFT), (PELVIS, RIGHT)]


def _legs() -> tuple[np.ndarray, np.ndarray]:
    """A 1-D row of voxels: pelvis 0-9, left thigh 10-19, a gap 20-21, right thigh 22-31.

    Returns the truth and an all-occupied mask except the gap."""
    truth = np.full(32, -1)
    truth[0:10], truth[10:20], truth[22:32] = PELVIS, LEFT, RIGHT
    occupied = truth >= 0
    return truth, occupied


def test_an_ellipsoid_across_both_thighs_is_one_bridge() -> None:
    truth, occupied = _legs()
    labels = np.full(32, -1)
    labels[0:10] = 0  # the pelvis alone
    labels[10:32] = 1  # both thighs in one ellipsoid
    content = part_content(labels, truth, occupied, 2, JOINTS)
    assert content.n_bridging == content.n_bridging_branches == 1
    assert content.ellipsoids[0].bridges == ()
    assert content.ellipsoids[1].bridges == ((LEFT, RIGHT),)
    assert content.ellipsoids[1].across_branches == ((LEFT, RIGHT),)  # siblings


def test_an_ellipsoid_across_a_joint_is_no_bridge() -> None:
    truth, occupied = _legs()
    labels = np.full(32, -1)
    labels[0:20] = 0  # pelvis and left thigh: joined
    labels[22:32] = 1
    content = part_content(labels, truth, occupied, 2, JOINTS)
    assert content.n_bridging == 0
    assert [c.bridges for c in content.ellipsoids] == [(), ()]


def test_the_share_is_of_the_part_and_the_threshold_inclusive() -> None:
    truth, occupied = _legs()
    labels = np.full(32, 0)
    labels[0:10] = 1  # the pelvis its own
    labels[12:20] = 2  # ellipsoid 0 keeps 2 of the left thigh's 10 voxels: 20 %
    content = part_content(labels, truth, occupied, 3, JOINTS)
    assert content.ellipsoids[0].bridges == ((LEFT, RIGHT),)
    # 1 of 10 voxels (10 %) no longer bridges, 21 % required does not either.
    labels[11] = 2
    assert part_content(labels, truth, occupied, 3, JOINTS).n_bridging == 0
    labels[11] = 0
    assert part_content(labels, truth, occupied, 3, JOINTS, min_share=0.21).n_bridging == 0


def test_a_chain_across_two_joints_bridges_along_the_chain() -> None:
    # Upper arm (0) - forearm (1) - hand (2) straight, and a torso (3) the arm hangs from:
    # one ellipsoid takes the whole arm, another the torso and the hand beside it.
    truth = np.repeat([0, 1, 2, 3], 5)
    labels = np.repeat([0, 0, 0, 1], 5)
    labels[10:12] = 1  # 2 of the hand's 5 voxels with the torso
    joints = [(3, 0), (0, 1), (1, 2)]
    content = part_content(labels, truth, np.ones(20, bool), 2, joints)
    arm, torso = content.ellipsoids
    assert arm.bridges == ((0, 2),)  # upper arm and hand: not joined
    assert torso.bridges == ((2, 3),)  # hand and torso, its great-grandparent
    assert arm.across_branches == torso.across_branches == ()
    assert (content.n_bridging, content.n_bridging_branches) == (2, 0)


def test_parts_of_two_objects_are_unjoined_and_every_pair_counts_once() -> None:
    # Two roots (two objects), both in ellipsoid 0, which also holds a third unjoined part.
    truth = np.repeat([0, 1, 2], 5)
    labels = np.zeros(15, dtype=int)
    content = part_content(labels, truth, np.ones(15, bool), 1, [])
    assert content.ellipsoids[0].bridges == ((0, 1), (0, 2), (1, 2))
    assert content.ellipsoids[0].across_branches == ((0, 1), (0, 2), (1, 2))
    assert content.n_bridging == content.n_bridging_branches == 1  # an ellipsoid counts once


def test_shares_voxel_counts_and_the_count_ratio() -> None:
    truth, occupied = _legs()
    occupied[20] = True  # a hull voxel of no true part, taken by ellipsoid 1
    labels = np.full(32, -1)
    labels[0:13] = 0  # all the pelvis, 3 of the left thigh
    labels[13:21] = 1  # 7 of the left thigh and the surplus voxel
    labels[31] = 2  # one voxel of the right thigh; 22-30 left unassigned
    content = part_content(labels, truth, occupied, 4, JOINTS)
    first, second, third, empty = content.ellipsoids
    assert (first.n_voxels, first.outside_share) == (13, 0.0)
    assert [(s.part, s.n_voxels) for s in first.parts] == [(PELVIS, 10), (LEFT, 3)]
    assert [s.share for s in first.parts] == pytest.approx([10 / 13, 3 / 13])
    assert [s.of_part for s in first.parts] == pytest.approx([1.0, 0.3])
    assert (second.n_voxels, second.outside_share) == (8, pytest.approx(1 / 8))
    assert [(s.part, s.share) for s in second.parts] == [(LEFT, pytest.approx(7 / 8))]
    assert [(s.part, s.of_part) for s in third.parts] == [(RIGHT, pytest.approx(0.1))]
    assert (empty.n_voxels, empty.parts, empty.outside_share) == (0, (), 0.0)
    assert content.n_true_parts == 3
    assert content.count_ratio == pytest.approx(4 / 3)


def test_voxels_that_are_not_occupied_are_not_counted() -> None:
    truth, _ = _legs()
    labels = np.where(truth >= 0, 0, -1)  # everything in one ellipsoid ...
    occupied = truth == PELVIS  # ... but only the pelvis is occupied
    content = part_content(labels, truth, occupied, 1, JOINTS)
    assert (content.n_bridging, content.n_true_parts) == (0, 1)
    assert content.ellipsoids[0].n_voxels == 10


def test_a_frame_without_true_parts_has_no_ratio() -> None:
    content = part_content(np.zeros(4, int), np.full(4, -1), np.ones(4, bool), 1, [])
    assert content.n_true_parts == 0
    assert math.isnan(content.count_ratio)
    assert content.ellipsoids[0].outside_share == 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"labels": np.zeros(3, int)}, "must have one shape"),
        ({"n_ellipsoids": -1}, "n_ellipsoids must be an integer >= 0, got -1"),
        ({"labels": np.full(4, 2)}, "labels must be in -1 .. 1, got 2 .. 2"),
        ({"min_share": 0.0}, "min_share must be in (0, 1], got 0.0"),
    ],
)
def test_bad_arguments_are_named(kwargs, message) -> None:
    args = {
        "labels": np.zeros(4, int),
        "truth": np.zeros(4, int),
        "occupied": np.ones(4, bool),
        "n_ellipsoids": 2,
        "joints": [],
    }
    args.update(kwargs)
    min_share = args.pop("min_share", 0.2)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        part_content(**args, min_share=min_share)
