"""Quaternion conventions: (x, y, z, w) with w >= 0, stacks equal single conversions."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix


def test_stacked_conversion_equals_one_at_a_time_with_nonnegative_w() -> None:
    matrices = Rotation.random(50, rng=np.random.default_rng(3)).as_matrix()
    stacked = matrix_to_quaternion(matrices)
    single = np.array([matrix_to_quaternion(m) for m in matrices])
    assert stacked.shape == (50, 4)
    assert np.array_equal(stacked, single)
    assert np.all(stacked[:, 3] >= 0)
    # scipy itself returns w < 0 for some of these: the sign flip is exercised.
    assert np.any(Rotation.from_matrix(matrices).as_quat()[:, 3] < 0)
    assert np.allclose(quaternion_to_matrix(stacked[7]), matrices[7])


def test_an_empty_stack_gives_no_quaternions() -> None:
    assert matrix_to_quaternion(np.zeros((0, 3, 3))).shape == (0, 4)
