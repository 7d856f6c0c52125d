"""Rotation helpers: quaternions are ``(x, y, z, w)`` as in ROS, with ``w >= 0``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["matrix_to_quaternion", "quaternion_to_matrix"]


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), ``w >= 0``, of a (3, 3) rotation matrix."""
    quat = Rotation.from_matrix(np.asarray(matrix, dtype=float)).as_quat()
    return -quat if quat[3] < 0 else quat


def quaternion_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w); normalized first."""
    return Rotation.from_quat(np.asarray(quat, dtype=float)).as_matrix()
