"""What the Loose-Limbed model publishes after each frame: parts, connections, voxel labels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vgd_ros.core.types import LabelledVoxels

__all__ = ["ConnectionState", "ModelState", "PartState"]


@dataclass(frozen=True)
class PartState:
    """One part (node) of the model.

    Attributes:
        id: stable part id (never reused).
        group: connected object of the part: parts touching each other, directly or through
            others, share it (numbered 0, 1, ... by their smallest part id).
        semi_axes: (3,) semi-axis lengths along the body x, y, z axes, longest first, metres.
        position: (3,) centre of the part (the mean of its voxels) in the world, metres.
        rotation: (3, 3) orientation, body → world (columns = body axes, right-handed).
        covariance: (6, 6) pose covariance over (x, y, z, rotation vector about world x, y, z),
            m² / rad²: the standard errors of the moment fit to the part's voxels, inflated while
            it is unseen.
        velocity: (3,) velocity of the centre, m/s.
        observation_count: frames in which the part was seen.
        frames_missing: consecutive frames without enough voxels (0 when seen this frame).
        tentative: the part is new and not yet confirmed (seen in fewer than ``confirm_frames``
            frames); it may vanish at its first frame unseen.
        ellipsoid_ids: ids of the frame's ellipsoids whose voxels the part holds most of.
    """

    id: int
    group: int
    semi_axes: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    covariance: np.ndarray
    velocity: np.ndarray
    observation_count: int
    frames_missing: int
    tentative: bool = False
    ellipsoid_ids: tuple[int, ...] = ()


@dataclass(frozen=True)
class ConnectionState:
    """One connection (edge) of the model between parts ``part_a < part_b``.

    Attributes:
        part_a, part_b: the part ids.
        joint_in_a, joint_in_b: (3,) joint centre in each part's body frame, metres.
        joint_world: (3,) midpoint of the two in the world, metres.
        joint_residual: distance between the two at this frame, metres.
        relative_rotation: (3, 3) mean of ``R_a^T R_b`` over the recent frames of contact.
        relative_translation: (3,) mean of ``R_a^T (c_b - c_a)``, metres.
        relative_covariance: (6, 6) covariance of the deviation (translation along a's axes,
            rotation vector of ``mean^T R_a^T R_b`` about b's axes), m² / rad².
        probability: probability that the connection is real: the share of frames in contact
            since it was first seen (Laplace's rule).
        observation_count: frames since the connection was first seen.
        support: frames in which the two parts were seen in contact (the evidence the
            spanning tree maximizes).
    """

    part_a: int
    part_b: int
    joint_in_a: np.ndarray
    joint_in_b: np.ndarray
    joint_world: np.ndarray
    joint_residual: float
    relative_rotation: np.ndarray
    relative_translation: np.ndarray
    relative_covariance: np.ndarray
    probability: float
    observation_count: int
    support: int


@dataclass(frozen=True)
class ModelState:
    """The model after one frame.

    Attributes:
        stamp_ns: stamp of the frame, nanoseconds.
        frame_count: frames processed so far.
        parts: the published parts (seen within ``published_missing`` frames; tentative ones
            flagged) in increasing id order.
        connections: the published connections (confirmed, in contact this frame, a spanning
            forest), sorted by ``(part_a, part_b)``.
        association: part id holding most of the voxels of each input ellipsoid, indexed like
            the ``ellipsoids`` argument of the update (-1: none).
        part_voxels: the frame's occupied voxels labelled with the model's own part ids (-1:
            explained by no part); None where the state was read from a message.
    """

    stamp_ns: int
    frame_count: int
    parts: tuple[PartState, ...]
    connections: tuple[ConnectionState, ...]
    association: tuple[int, ...]
    part_voxels: LabelledVoxels | None = None

    def part(self, part_id: int) -> PartState:
        """The part with id ``part_id``; KeyError if there is none."""
        for p in self.parts:
            if p.id == part_id:
                return p
        raise KeyError(part_id)
