"""Ellipsoids, joints and their RViz / Foxglove markers: rclpy messages ↔ core types."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from vgd_msgs.msg import Ellipsoid as EllipsoidMsg
from vgd_msgs.msg import EllipsoidArray, JointArray
from vgd_msgs.msg import Joint as JointMsg
from visualization_msgs.msg import Marker, MarkerArray

from vgd_ros.conversions.camera import check_coordinates, ns_to_time, time_to_ns
from vgd_ros.core.rotations import matrix_to_quaternion
from vgd_ros.core.types import DecompositionResult, Ellipsoid, Joint
from vgd_ros.errors import MessageError

__all__ = [
    "PALETTE",
    "decomposition_markers",
    "ellipsoids_from_msg",
    "ellipsoids_to_msg",
    "joints_from_msg",
    "joints_to_msg",
    "part_color",
    "part_markers",
]

#: Twelve well separated colours (RGB in [0, 1]); part ``i`` gets ``PALETTE[i % 12]``.
PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.90, 0.10, 0.29), (0.24, 0.71, 0.29), (1.00, 0.88, 0.10), (0.00, 0.51, 0.78),
    (0.96, 0.51, 0.19), (0.57, 0.12, 0.71), (0.27, 0.94, 0.94), (0.94, 0.20, 0.90),
    (0.74, 0.96, 0.05), (0.98, 0.75, 0.83), (0.00, 0.50, 0.50), (0.67, 0.43, 0.16),
)  # fmt: skip


def part_color(index: int, alpha: float = 0.8) -> ColorRGBA:
    r, g, b = PALETTE[index % len(PALETTE)]
    return ColorRGBA(r=r, g=g, b=b, a=alpha)


def _point(v: np.ndarray) -> Point:
    return Point(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _set_vector(target, v: np.ndarray) -> None:
    target.x, target.y, target.z = float(v[0]), float(v[1]), float(v[2])


def ellipsoid_to_msg(ellipsoid: Ellipsoid, quaternion: np.ndarray | None = None) -> EllipsoidMsg:
    """``quaternion`` (x, y, z, w) of ``ellipsoid.rotation`` when already computed."""
    msg = EllipsoidMsg()
    msg.id = int(ellipsoid.id)
    msg.group = int(ellipsoid.group)
    msg.center = _point(ellipsoid.center)
    for target, axis in zip((msg.axis_a, msg.axis_b, msg.axis_c), ellipsoid.axes):
        _set_vector(target, axis)
    if quaternion is None:
        quaternion = matrix_to_quaternion(ellipsoid.rotation)
    qx, qy, qz, qw = quaternion
    msg.orientation.x, msg.orientation.y = float(qx), float(qy)
    msg.orientation.z, msg.orientation.w = float(qz), float(qw)
    _set_vector(msg.semi_axes, ellipsoid.semi_axes)
    msg.n_voxels = int(ellipsoid.n_voxels)
    msg.empty_ratio = float(ellipsoid.empty_ratio)
    return msg


def ellipsoids_to_msg(result: DecompositionResult, *, frame_id: str) -> EllipsoidArray:
    msg = EllipsoidArray()
    msg.header.stamp = ns_to_time(result.stamp_ns)
    msg.header.frame_id = frame_id
    msg.voxel_size = float(result.geometry.resolution)
    quaternions = matrix_to_quaternion(
        np.reshape([e.rotation for e in result.ellipsoids], (-1, 3, 3))
    )
    msg.ellipsoids = [ellipsoid_to_msg(e, q) for e, q in zip(result.ellipsoids, quaternions)]
    return msg


def ellipsoids_from_msg(msg: EllipsoidArray) -> tuple[int, tuple[Ellipsoid, ...]]:
    """The stamp (ns) and ellipsoids of a message.

    Raises:
        MessageError: a centre or axis not finite or beyond
            :data:`~vgd_ros.conversions.camera.MAX_COORDINATE_M`, or axes that are not a
            right-handed, orthogonal frame of positive lengths, longest first
            (EllipsoidArray.msg).
    """
    ellipsoids = []
    for e in msg.ellipsoids:
        axes = np.stack([_vec(e.axis_a), _vec(e.axis_b), _vec(e.axis_c)])
        center = np.array([e.center.x, e.center.y, e.center.z])
        check_coordinates(f"ellipsoids[{e.id}].center", center)
        check_coordinates(f"ellipsoids[{e.id}].axis_a/b/c", axes)
        _check_axes(e.id, axes)
        ellipsoids.append(
            Ellipsoid(
                id=int(e.id),
                center=center,
                axes=axes,
                n_voxels=int(e.n_voxels),
                empty_ratio=float(e.empty_ratio),
                group=int(e.group),
            )
        )
    return time_to_ns(msg.header.stamp), tuple(ellipsoids)


def _check_axes(ellipsoid_id: int, axes: np.ndarray) -> None:
    """Refuse semi-axes that no fit gives: a zero, mis-ordered, skewed or left-handed frame would
    fail later, far from the message (a NaN rotation, scipy's "non-positive determinant")."""
    lengths = np.linalg.norm(axes, axis=1)
    # Equal semi-axes (a rod's two thin ones at min_semi_axis) come out of the fit's unit
    # directions a last bit apart, in either order.
    tolerance = 1 - 1e-9
    if not (
        lengths[2] > 0
        and lengths[0] >= lengths[1] * tolerance
        and lengths[1] >= lengths[2] * tolerance
    ):
        raise MessageError(
            f"ellipsoids[{ellipsoid_id}]: semi-axis lengths {lengths.tolist()} must be positive, "
            "longest first (axis_a, axis_b, axis_c)"
        )
    unit = axes / lengths[:, None]
    if not np.allclose(unit @ unit.T, np.eye(3), atol=1e-3) or np.linalg.det(unit) < 0:
        raise MessageError(
            f"ellipsoids[{ellipsoid_id}]: axes {axes.tolist()} are not a right-handed "
            "orthogonal frame"
        )


def joints_to_msg(result: DecompositionResult, *, frame_id: str) -> JointArray:
    msg = JointArray()
    msg.header.stamp = ns_to_time(result.stamp_ns)
    msg.header.frame_id = frame_id
    for joint in result.joints:
        j = JointMsg()
        j.id, j.ellipsoid_a, j.ellipsoid_b = (
            int(joint.id),
            int(joint.ellipsoid_a),
            int(joint.ellipsoid_b),
        )
        j.position = _point(joint.position)
        _set_vector(j.v1, joint.v1)
        _set_vector(j.v2, joint.v2)
        j.n_contacts = int(joint.n_contacts)
        msg.joints.append(j)
    return msg


def joints_from_msg(msg: JointArray) -> tuple[int, tuple[Joint, ...]]:
    """The stamp (ns) and joints of a message.

    Raises:
        MessageError: a position, v1 or v2 not finite or beyond
            :data:`~vgd_ros.conversions.camera.MAX_COORDINATE_M`.
    """
    joints = []
    for j in msg.joints:
        position = np.array([j.position.x, j.position.y, j.position.z])
        v1, v2 = _vec(j.v1), _vec(j.v2)
        for name, value in (("position", position), ("v1", v1), ("v2", v2)):
            check_coordinates(f"joints[{j.id}].{name}", value)
        joints.append(
            Joint(
                id=int(j.id),
                ellipsoid_a=int(j.ellipsoid_a),
                ellipsoid_b=int(j.ellipsoid_b),
                position=position,
                v1=v1,
                v2=v2,
                n_contacts=int(j.n_contacts),
            )
        )
    return time_to_ns(msg.header.stamp), tuple(joints)


def ellipsoid_marker(
    marker_id: int, center: np.ndarray, quaternion: np.ndarray, semi_axes: np.ndarray,
    *, namespace: str, color: ColorRGBA,
) -> Marker:  # fmt: skip
    """A SPHERE marker: scale = full diameters, pose = centre and body orientation
    (quaternion x, y, z, w)."""
    m = Marker()
    m.ns, m.id, m.type, m.action = namespace, int(marker_id), Marker.SPHERE, Marker.ADD
    m.pose.position = _point(center)
    qx, qy, qz, qw = quaternion
    m.pose.orientation.x, m.pose.orientation.y = float(qx), float(qy)
    m.pose.orientation.z, m.pose.orientation.w = float(qz), float(qw)
    # A degenerate axis would make the marker invisible; keep a hair of thickness.
    d = np.maximum(2.0 * np.asarray(semi_axes, dtype=float), 1e-4)
    m.scale.x, m.scale.y, m.scale.z = float(d[0]), float(d[1]), float(d[2])
    m.color = color
    m.lifetime = Duration(sec=0, nanosec=0)
    return m


def joint_lines_marker(
    segments: Sequence[tuple[np.ndarray, np.ndarray]], *, namespace: str, width: float
) -> Marker:
    """One LINE_LIST marker with a segment per (start, end) pair."""
    m = Marker()
    m.ns, m.id, m.type, m.action = namespace, 0, Marker.LINE_LIST, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = float(width)
    m.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)
    m.points = [_point(p) for segment in segments for p in segment]
    return m


def part_markers(
    bodies: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray]],
    joints: Sequence[tuple[np.ndarray, int, int]],
    *,
    namespaces: tuple[str, str],
    stamp_ns: int,
    frame_id: str,
    line_width: float,
    clear: bool,
) -> MarkerArray:
    """SPHERE markers of ``(id, centre, rotation, semi_axes)`` bodies and one LINE_LIST of
    ``(joint position, body a, body b)`` joints drawn joint → both centres; ``clear`` prepends a
    DELETEALL. Marker id and colour are the body id, so a stable id keeps its colour."""
    markers = MarkerArray()
    if clear:
        delete_all = Marker()
        delete_all.action = Marker.DELETEALL
        markers.markers.append(delete_all)
    body_ns, joint_ns = namespaces
    quaternions = matrix_to_quaternion(np.reshape([b[2] for b in bodies], (-1, 3, 3)))
    for (body_id, center, _, semi_axes), quaternion in zip(bodies, quaternions):
        markers.markers.append(
            ellipsoid_marker(
                body_id,
                center,
                quaternion,
                semi_axes,
                namespace=body_ns,
                color=part_color(body_id),
            )
        )
    centers = {b[0]: b[1] for b in bodies}
    segments = [
        seg
        for position, a, b in joints
        if a in centers and b in centers
        for seg in ((position, centers[a]), (position, centers[b]))
    ]
    markers.markers.append(joint_lines_marker(segments, namespace=joint_ns, width=line_width))
    stamp = ns_to_time(stamp_ns)
    for m in markers.markers:
        m.header.stamp = stamp
        m.header.frame_id = frame_id
    return markers


def decomposition_markers(
    result: DecompositionResult, *, frame_id: str, previous_count: int
) -> MarkerArray:
    """Markers of one decomposition: ellipsoids and joints (joint → both centres).

    Marker ids are the ellipsoid ids, so a part keeps its id and colour while the decomposition
    keeps its order. When fewer ellipsoids remain than ``previous_count`` (the number published
    last time), the array starts with a DELETEALL so vanished parts disappear.
    """
    return part_markers(
        [(e.id, e.center, e.rotation, e.semi_axes) for e in result.ellipsoids],
        [(j.position, j.ellipsoid_a, j.ellipsoid_b) for j in result.joints],
        namespaces=("ellipsoids", "joints"),
        stamp_ns=result.stamp_ns,
        frame_id=frame_id,
        line_width=result.geometry.resolution / 2,
        clear=len(result.ellipsoids) < previous_count,
    )
