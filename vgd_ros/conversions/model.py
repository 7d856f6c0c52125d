"""The Loose-Limbed model: core state → ``vgd_msgs/LooseLimbedModel`` and markers."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseWithCovariance
from vgd_msgs.msg import LimbConnection, LimbPart, LooseLimbedModel
from visualization_msgs.msg import MarkerArray

from vgd_ros.conversions.camera import ns_to_time, time_to_ns
from vgd_ros.conversions.parts import part_markers
from vgd_ros.core.model.state import ConnectionState, ModelState, PartState
from vgd_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix

__all__ = ["model_from_msg", "model_markers", "model_to_msg"]


def _point(v: np.ndarray) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _pose(
    position: np.ndarray, quaternion: np.ndarray, covariance: np.ndarray
) -> PoseWithCovariance:
    pose = PoseWithCovariance()
    pose.pose.position = _point(position)
    qx, qy, qz, qw = quaternion
    pose.pose.orientation.x, pose.pose.orientation.y = float(qx), float(qy)
    pose.pose.orientation.z, pose.pose.orientation.w = float(qz), float(qw)
    pose.covariance = np.asarray(covariance, dtype=float).reshape(36)
    return pose


def model_to_msg(state: ModelState, *, frame_id: str) -> LooseLimbedModel:
    msg = LooseLimbedModel()
    msg.header.stamp = ns_to_time(state.stamp_ns)
    msg.header.frame_id = frame_id
    msg.frame_count = int(state.frame_count)
    quats = matrix_to_quaternion(
        np.reshape(
            [p.rotation for p in state.parts] + [c.relative_rotation for c in state.connections],
            (-1, 3, 3),
        )
    )
    for p, quat in zip(state.parts, quats):
        part = LimbPart()
        part.id, part.group = int(p.id), int(p.group)
        part.semi_axes.x, part.semi_axes.y, part.semi_axes.z = (float(v) for v in p.semi_axes)
        part.pose = _pose(p.position, quat, p.covariance)
        part.velocity.x, part.velocity.y, part.velocity.z = (float(v) for v in p.velocity)
        part.observation_count = int(p.observation_count)
        part.frames_missing = int(p.frames_missing)
        part.tentative = bool(p.tentative)
        part.ellipsoid_ids = [int(e) for e in p.ellipsoid_ids]
        msg.parts.append(part)
    for c, quat in zip(state.connections, quats[len(state.parts) :]):
        conn = LimbConnection()
        conn.part_a, conn.part_b = int(c.part_a), int(c.part_b)
        conn.joint_in_a, conn.joint_in_b = _point(c.joint_in_a), _point(c.joint_in_b)
        conn.joint_world = _point(c.joint_world)
        conn.joint_residual = float(c.joint_residual)
        covariance = _in_parent_axes(c.relative_covariance, c.relative_rotation)
        conn.relative_pose = _pose(c.relative_translation, quat, covariance)
        conn.probability = float(c.probability)
        conn.observation_count = int(c.observation_count)
        msg.connections.append(conn)
    return msg


def _in_parent_axes(
    covariance: np.ndarray, rotation: np.ndarray, *, inverse: bool = False
) -> np.ndarray:
    """A relative pose's covariance with its rotation block about part_a's axes (ROS
    PoseWithCovariance: rotations about the parent frame's x, y, z), from the core's rotation
    vector of ``mean^T R`` (about part_b's axes at the mean): ``R = M exp(d) = exp(M d) M``, so
    the parent-axes deviation is ``M d``. ``inverse``: back to the core's."""
    transform = np.eye(6)
    transform[3:, 3:] = rotation.T if inverse else rotation
    return transform @ covariance @ transform.T


def _vector(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _quaternion(pose: PoseWithCovariance) -> np.ndarray:
    q = pose.pose.orientation
    return np.array([q.x, q.y, q.z, q.w], dtype=float)


def model_from_msg(msg: LooseLimbedModel) -> ModelState:
    """The model state a message carries, for pictures and offline tools.

    What the message does not carry is left empty: ``association`` (the input ellipsoids are
    not in the message), ``part_voxels`` (None) and each connection's ``support`` (0).
    """
    parts = tuple(
        PartState(
            id=int(p.id),
            group=int(p.group),
            semi_axes=_vector(p.semi_axes),
            position=_vector(p.pose.pose.position),
            rotation=quaternion_to_matrix(_quaternion(p.pose)),
            covariance=np.reshape(p.pose.covariance, (6, 6)).astype(float),
            velocity=_vector(p.velocity),
            observation_count=int(p.observation_count),
            frames_missing=int(p.frames_missing),
            tentative=bool(p.tentative),
            ellipsoid_ids=tuple(int(e) for e in p.ellipsoid_ids),
        )
        for p in msg.parts
    )
    connections = tuple(
        ConnectionState(
            part_a=int(c.part_a),
            part_b=int(c.part_b),
            joint_in_a=_vector(c.joint_in_a),
            joint_in_b=_vector(c.joint_in_b),
            joint_world=_vector(c.joint_world),
            joint_residual=float(c.joint_residual),
            relative_rotation=quaternion_to_matrix(_quaternion(c.relative_pose)),
            relative_translation=_vector(c.relative_pose.pose.position),
            relative_covariance=_in_parent_axes(
                np.reshape(c.relative_pose.covariance, (6, 6)).astype(float),
                quaternion_to_matrix(_quaternion(c.relative_pose)),
                inverse=True,
            ),
            probability=float(c.probability),
            observation_count=int(c.observation_count),
            support=0,
        )
        for c in msg.connections
    )
    return ModelState(
        stamp_ns=time_to_ns(msg.header.stamp),
        frame_count=int(msg.frame_count),
        parts=parts,
        connections=connections,
        association=(),
    )


def model_markers(state: ModelState, *, frame_id: str, voxel_size: float) -> MarkerArray:
    """Parts as SPHERE markers (id and colour = part id, stable over frames) and connections
    as lines joint → both part centres. Starts with DELETEALL, since parts come and go."""
    return part_markers(
        [(p.id, p.position, p.rotation, p.semi_axes) for p in state.parts],
        [(c.joint_world, c.part_a, c.part_b) for c in state.connections],
        namespaces=("parts", "connections"),
        stamp_ns=state.stamp_ns,
        frame_id=frame_id,
        line_width=voxel_size / 2,
        clear=True,
    )
