"""Rotation helpers: quaternions are ``(x, y, z, w)`` as in ROS, with ``w >= 0``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["matrix_to_quaternion", "quaternion_to_matrix"]


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w), ``w >= 0``, of (..., 3, 3) rotation matrices: (..., 4).

    Pass a whole stack at once where there are many: scipy's per-call overhead, not the maths,
    is what a loop of single conversions pays for.
    """
    matrix = np.asarray(matrix, dtype=float)
    if matrix.ndim > 2 and matrix.shape[0] == 0:
        return np.zeros((0, 4))
    quat = Rotation.from_matrix(matrix).as_quat()
    return np.where(quat[..., 3:] < 0, -quat, quat)


def quaternion_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w); normalized first."""
    return Rotation.from_quat(np.asarray(quat, dtype=float)).as_matrix()
