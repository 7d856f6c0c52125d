"""Ground truth of synthetic scenes: ``vgd_msgs/GroundTruth`` ↔ :class:`GroundTruthFrame`."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, Pose
from vgd_msgs import msg as vgd_msg

from vgd_ros.conversions.camera import ns_to_time, time_to_ns
from vgd_ros.core.rotations import matrix_to_quaternion, quaternion_to_matrix
from vgd_ros.core.synthetic.shapes import PartShape
from vgd_ros.core.synthetic.skeleton import GroundTruthFrame, GroundTruthPart
from vgd_ros.errors import MessageError

__all__ = ["ground_truth_from_msg", "ground_truth_to_msg"]


def ground_truth_to_msg(frame: GroundTruthFrame) -> vgd_msg.GroundTruth:
    """The message of one frame's ground truth (poses in ``frame.frame_id``)."""
    msg = vgd_msg.GroundTruth()
    msg.header.stamp = ns_to_time(frame.stamp_ns)
    msg.header.frame_id = frame.frame_id
    msg.scene = frame.scene
    msg.background_only = bool(frame.background_only)
    msg.parts = [_part_to_msg(p) for p in frame.parts]
    return msg


def ground_truth_from_msg(msg: vgd_msg.GroundTruth) -> GroundTruthFrame:
    """The core ground truth of a message.

    Raises:
        MessageError: an unknown shape, non-positive radii, a non-unit quaternion, or a parent id
            that names no part.
    """
    parts = tuple(_part_from_msg(p, i) for i, p in enumerate(msg.parts))
    ids = {p.id for p in parts}
    for p in parts:
        if p.parent_id not in ids:
            raise MessageError(
                f"ground_truth.parts[{p.name!r}].parent_id {p.parent_id!r} "
                f"names no part (ids: {sorted(ids)})"
            )
    return GroundTruthFrame(
        stamp_ns=time_to_ns(msg.header.stamp),
        scene=msg.scene,
        background_only=bool(msg.background_only),
        parts=parts,
        frame_id=msg.header.frame_id,
    )


def _point(v: np.ndarray) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _part_to_msg(part: GroundTruthPart) -> vgd_msg.GroundTruthPart:
    m = vgd_msg.GroundTruthPart()
    m.id, m.name = int(part.id), part.name
    m.object_id, m.parent_id = int(part.object_id), int(part.parent_id)
    s = part.shape
    m.shape = int(s.kind)
    m.half_length = float(s.half_length)
    m.radii.x, m.radii.y, m.radii.z = (float(r) for r in s.radii)
    m.exponent_axial, m.exponent_section = float(s.exponent_axial), float(s.exponent_section)
    pose = Pose()
    pose.position = _point(part.position)
    qx, qy, qz, qw = matrix_to_quaternion(part.rotation)
    pose.orientation.x, pose.orientation.y = float(qx), float(qy)
    pose.orientation.z, pose.orientation.w = float(qz), float(qw)
    m.pose = pose
    m.joint_position = _point(part.joint_position)
    return m


def _part_from_msg(m: vgd_msg.GroundTruthPart, index: int) -> GroundTruthPart:
    field = f"ground_truth.parts[{index}]"
    kind = int(m.shape)
    radii = np.array([m.radii.x, m.radii.y, m.radii.z])
    exponents = (float(m.exponent_axial), float(m.exponent_section))
    # Fields the shape does not use (GroundTruthPart.msg) may be left at 0 by a producer.
    if kind != vgd_msg.GroundTruthPart.SHAPE_SUPERQUADRIC:
        exponents = (1.0, 1.0)
    if kind == vgd_msg.GroundTruthPart.SHAPE_SPHERE:
        radii = np.full(3, radii[0])
    try:
        shape = PartShape(kind, float(m.half_length), radii, *exponents)
    except ValueError as err:
        raise MessageError(f"{field} ({m.name!r}): {err}") from None
    q = m.pose.orientation
    quat = np.array([q.x, q.y, q.z, q.w])
    # As the rig's: a quaternion typed with 4 decimals is off unit length by ~1e-5.
    if not np.all(np.isfinite(quat)) or abs(np.linalg.norm(quat) - 1.0) > 1e-3:
        raise MessageError(f"{field}.pose.orientation {quat.tolist()} is not a unit quaternion")
    quat = quat / np.linalg.norm(quat)
    p, j = m.pose.position, m.joint_position
    return GroundTruthPart(
        id=int(m.id),
        name=m.name,
        object_id=int(m.object_id),
        parent_id=int(m.parent_id),
        shape=shape,
        rotation=quaternion_to_matrix(quat),
        position=np.array([p.x, p.y, p.z]),
        joint_position=np.array([j.x, j.y, j.z]),
    )
