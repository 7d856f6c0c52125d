"""Rotation helpers of the Loose-Limbed model: batched exponential and logarithm maps of SO(3)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["exp_so3_batch", "log_so3_batch"]


def exp_so3_batch(w: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations of (K, 3) rotation vectors (radians), Rodrigues' formula."""
    theta = np.linalg.norm(w, axis=1)
    k = np.zeros((len(w), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


# Above this angle the antisymmetric part loses precision (sin θ → 0): scipy's quaternion path.
_NEAR_PI = np.pi - 1e-3


def log_so3_batch(rotations: np.ndarray) -> np.ndarray:
    """(K, 3) rotation vectors of (K, 3, 3) rotation matrices.

    Closed form θ / (2 sin θ) · vee(R - R^T); it is an order of magnitude cheaper than a
    scipy ``Rotation`` round trip, which only the rare angles near π still take.
    """
    vee = np.stack(
        [
            rotations[:, 2, 1] - rotations[:, 1, 2],
            rotations[:, 0, 2] - rotations[:, 2, 0],
            rotations[:, 1, 0] - rotations[:, 0, 1],
        ],
        axis=1,
    )
    cos = np.clip((np.trace(rotations, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    small = theta < 1e-6
    scale = np.where(small, 0.5, theta / (2.0 * np.sin(np.where(small, 1.0, theta))))
    out = vee * scale[:, None]
    near_pi = theta > _NEAR_PI
    if np.any(near_pi):
        out[near_pi] = Rotation.from_matrix(rotations[near_pi]).as_rotvec()
    return out
