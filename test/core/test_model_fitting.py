"""The model's E and M steps and its contacts, on voxel sets with a known answer."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.core.model.contacts import count_pairs, label_contacts, objects, spanning_forest
from vgd_ros.core.model.fitting import assign_voxels, constrain_centres, fit_moments
from vgd_ros.core.model.geometry import exp_so3_batch, log_so3_batch
from vgd_ros.core.model.kernels import part_moments

VOXEL = 0.01


def solid(centre, rotation, semi_axes) -> np.ndarray:
    """Lattice voxel centres inside a solid ellipsoid."""
    reach = max(semi_axes) + VOXEL
    axis = np.arange(-reach, reach + VOXEL / 2, VOXEL)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    points = grid + np.round(np.asarray(centre) / VOXEL) * VOXEL
    body = (points - centre) @ rotation
    return points[np.sum((body / semi_axes) ** 2, axis=1) <= 1.0]


def one_part(points):
    return np.zeros(len(points), dtype=np.int64)


def test_moments_recover_a_solid_ellipsoid():
    rotation = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    semi = np.array([0.12, 0.06, 0.03])
    points = solid([0.1, 0.2, 0.3], rotation, semi)
    fit = fit_moments(points, one_part(points), rotation[None], VOXEL, observable_gap=0.3)
    assert np.allclose(fit.centre[0], [0.1, 0.2, 0.3], atol=VOXEL / 2)
    assert np.allclose(fit.semi_axes[0], semi, atol=VOXEL / 2)
    assert np.allclose(fit.rotation[0], rotation, atol=0.05)
    assert 0.9 < fit.fill[0] < 1.1
    assert fit.count[0] == len(points)


def test_the_fit_turns_a_wrong_prior_to_the_principal_axes():
    rotation = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()
    points = solid([0.0, 0.0, 0.0], rotation, [0.12, 0.06, 0.03])
    fit = fit_moments(points, one_part(points), np.eye(3)[None], VOXEL, observable_gap=0.3)
    angle = np.linalg.norm(log_so3_batch(fit.rotation[0].T @ rotation[None]))
    assert angle < 0.02


def test_a_spin_about_a_round_axis_is_not_observable_and_stays_as_predicted():
    points = solid([0.0, 0.0, 0.0], np.eye(3), [0.12, 0.04, 0.04])  # round about x
    prior = Rotation.from_rotvec([0.7, 0.0, 0.0]).as_matrix()  # spun about x
    fit = fit_moments(points, one_part(points), prior[None], VOXEL, observable_gap=0.3)
    assert np.allclose(fit.rotation[0], prior, atol=1e-4)


def test_fill_tells_a_bent_set_from_an_ellipsoid():
    bar = solid([0.0, 0.0, 0.0], np.eye(3), [0.12, 0.03, 0.03])
    upright = solid([0.12, 0.12, 0.0], np.eye(3), [0.03, 0.12, 0.03])
    bent = np.unique(np.round(np.vstack([bar, upright]) / VOXEL), axis=0) * VOXEL
    fits = fit_moments(
        np.vstack([bar, bent]),
        np.r_[np.zeros(len(bar), int), np.ones(len(bent), int)],
        np.stack([np.eye(3)] * 2),
        VOXEL,
        observable_gap=0.3,
    )
    assert fits.fill[0] > 0.85
    assert fits.fill[1] < 0.55


def test_a_part_without_voxels_keeps_its_prior():
    points = solid([0.0, 0.0, 0.0], np.eye(3), [0.05, 0.04, 0.03])
    prior = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    fit = fit_moments(
        points, one_part(points), np.stack([np.eye(3), prior]), VOXEL, observable_gap=0.3
    )
    assert fit.count.tolist() == [len(points), 0]
    assert np.array_equal(fit.rotation[1], prior)
    assert fit.fill[1] == 0.0


def test_voxels_go_to_the_ellipsoid_they_are_deepest_in_or_to_none():
    points = np.array([[0.0, 0.0, 0.0], [0.09, 0.0, 0.0], [0.2, 0.0, 0.0], [1.0, 0.0, 0.0]])
    centres = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    rotations = np.stack([np.eye(3)] * 2)
    semi = np.array([[0.1, 0.05, 0.05], [0.05, 0.05, 0.05]])
    index, radius = assign_voxels(points, centres, rotations, semi, outlier_radius=1.5)
    # (0.09, 0, 0): 0.9 deep in the first, 2.2 from the second's centre.
    assert index.tolist() == [0, 0, 1, -1]
    assert np.isclose(radius[1], 0.9)


def test_a_part_without_voxels_follows_its_joint():
    centres = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    # The joint is 0.1 m along x from part 0 and 0.1 m before part 1: part 1 belongs at 0.2.
    offset = np.array([0.1, 0.0, 0.0]) - np.array([-0.1, 0.0, 0.0])
    solved = constrain_centres(centres, np.array([100.0, 0.0]), [(0, 1, offset)], 20.0)
    assert np.allclose(solved[1], [0.2, 0.0, 0.0], atol=1e-3)
    assert np.allclose(solved[0], [0.0, 0.0, 0.0], atol=1e-3)
    # Without edges nothing moves.
    assert np.array_equal(constrain_centres(centres, np.ones(2), [], 20.0), centres)


def test_contacts_are_the_touching_label_pairs_with_their_midpoints():
    a = np.stack(np.meshgrid(*[np.arange(3) * VOXEL] * 3, indexing="ij"), -1).reshape(-1, 3)
    b = a + np.array([3 * VOXEL, 0.0, 0.0])  # the next three layers along x
    c = a + np.array([0.5, 0.0, 0.0])  # far away
    points = np.vstack([a, b, c])
    labels = np.r_[np.zeros(len(a), int), np.ones(len(b), int), np.full(len(c), 2)]
    contacts = label_contacts(points, labels, VOXEL)
    assert contacts.pairs.tolist() == [[0, 1]]
    # Each voxel of the 3×3 face touches the 2×2, 2×3 or 3×3 voxels across it: 4·4 + 4·6 + 9.
    assert contacts.counts.tolist() == [49]
    assert np.allclose(contacts.points[0], [2.5 * VOXEL, VOXEL, VOXEL])
    # Unlabelled voxels take no part; diagonal neighbours touch (26-connectivity).
    diagonal = np.array([[0.0, 0.0, 0.0], [VOXEL, VOXEL, VOXEL], [2 * VOXEL, 0.0, 0.0]])
    touching = label_contacts(diagonal, np.array([0, 1, -1]), VOXEL)
    assert touching.pairs.tolist() == [[0, 1]]
    assert touching.counts.tolist() == [1]
    assert objects([0, 1, 2], contacts.pairs) == {0: 0, 1: 0, 2: 1}


def test_pairs_are_counted_and_mapped_back():
    pairs, counts, inverse = count_pairs(np.array([2, 0, 2, 1]), np.array([5, 3, 5, 0]))
    assert pairs.tolist() == [[0, 3], [1, 0], [2, 5]]
    assert counts.tolist() == [1, 1, 2]
    assert pairs[inverse].tolist() == [[2, 5], [0, 3], [2, 5], [1, 0]]


def test_exp_and_log_are_inverse():
    w = np.array([[0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [2.0, 0.5, -1.0]])
    assert np.allclose(log_so3_batch(exp_so3_batch(w)), w, atol=1e-9)
    expected = Rotation.from_rotvec(w).as_matrix()
    assert np.allclose(exp_so3_batch(w), expected, atol=1e-12)


def test_the_spanning_forest_keeps_the_heaviest_edges_without_cycles():
    edges = [(5, (0, 1)), (1, (0, 2)), (4, (1, 2)), (2, (3, 4)), (4, (0, 1))]
    assert spanning_forest({0, 1, 2, 3, 4, 5}, edges) == [(0, 1), (1, 2), (3, 4)]


def test_compiled_e_and_m_steps_match_their_numpy_formulas():
    rng = np.random.default_rng(5)
    points = rng.uniform(-0.5, 0.5, (400, 3))
    k = 7
    centres = rng.uniform(-0.4, 0.4, (k, 3))
    rotations = Rotation.random(k, random_state=2).as_matrix()
    semi = rng.uniform(0.03, 0.2, (k, 3))
    index, radius = assign_voxels(points, centres, rotations, semi, outlier_radius=np.inf)
    body = np.einsum("nki,kij->nkj", points[:, None, :] - centres[None], rotations)
    r2 = ((body / semi[None]) ** 2).sum(axis=2)
    np.testing.assert_array_equal(index, np.argmin(r2, axis=1))
    np.testing.assert_allclose(radius, np.sqrt(r2.min(axis=1)), rtol=1e-12)
    index[::5] = -1  # left out of every part
    count, mean, covariance = part_moments(points + 100.0, index, k + 1)
    for part in range(k):
        mine = points[index == part] + 100.0
        assert count[part] == len(mine)
        np.testing.assert_allclose(mean[part], mine.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(
            covariance[part], np.cov(mine.T, bias=True), rtol=1e-9, atol=1e-12
        )
    assert count[k] == 0
    assert not mean[k].any()
    assert not covariance[k].any()
