"""Kinematic trees of rigid parts, their animation, and the ground truth they produce.

A :class:`Skeleton` is a tree of :class:`Bone` s. Every bone has a *joint frame* whose origin is
the joint with its parent; in the rest pose all joint frames are aligned with the object frame
(x forward, y left, z up, metres), which keeps animation readable: "lift the left arm to the
side" is a rotation about the forward axis x. A bone's solid is attached to its joint frame by a
fixed offset and rotation (the solid's body x axis runs along the limb).

A :class:`Motion` maps time (seconds since the object entered) to the object's root pose and
each bone's local rotation (in its parent's joint frame). :func:`pose_object` turns both into
world poses of every part.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.core.synthetic.shapes import PartShape

__all__ = [
    "Bone",
    "GroundTruthFrame",
    "GroundTruthPart",
    "Motion",
    "MotionState",
    "SceneObject",
    "Skeleton",
    "pose_object",
    "rot",
]


def rot(axis: str, degrees: float) -> np.ndarray:
    """(3, 3) rotation of ``degrees`` about the object-frame axis ``"x"``, ``"y"`` or ``"z"``."""
    return Rotation.from_euler(axis, degrees, degrees=True).as_matrix()


def _along(direction: np.ndarray) -> np.ndarray:
    """A rotation whose first column (body x) is the unit vector ``direction``."""
    x = np.asarray(direction, dtype=float)
    x = x / np.linalg.norm(x)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


@dataclass(frozen=True)
class Bone:
    """One rigid part of a kinematic tree.

    Attributes:
        name: part name, unique within the object.
        parent: name of the parent bone, ``None`` for the root.
        offset: (3,) joint position in the parent's joint frame, metres (root: ignored).
        shape: the solid.
        center: (3,) centre of the solid in this bone's joint frame, metres.
        axis: (3,) direction of the solid's body x axis in the joint frame.
    """

    name: str
    parent: str | None
    offset: np.ndarray
    shape: PartShape
    center: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    @classmethod
    def limb(
        cls,
        name: str,
        parent: str,
        offset: tuple[float, float, float],
        direction: tuple[float, float, float],
        length: float,
        radius: float,
        inset: float = 0.6,
        radius_y: float | None = None,
        radius_z: float | None = None,
    ) -> Bone:
        """A capsule from this joint along ``direction`` to a child joint ``length`` away.

        The segment is shortened by ``inset * radius`` at both ends so that neighbouring capsules
        overlap only near the joint (which stays inside both: the union is connected).
        """
        u = np.asarray(direction, dtype=float)
        u = u / np.linalg.norm(u)
        seg = max(length - 2 * inset * radius, 1e-3)
        shape = PartShape.capsule(seg, radius, radius_y, radius_z)
        return cls(name, parent, np.asarray(offset, dtype=float), shape, u * length / 2, u)


@dataclass(frozen=True)
class Skeleton:
    """Bones in tree order (every parent before its children)."""

    bones: tuple[Bone, ...]

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for bone in self.bones:
            if (bone.parent is None) != (bone is self.bones[0]) or (
                bone.parent is not None and bone.parent not in seen
            ):
                raise ValueError(f"bone {bone.name!r}: parent {bone.parent!r} not before it")
            seen.add(bone.name)

    def scaled(self, factor: float) -> Skeleton:
        """The same tree with every length multiplied by ``factor``."""
        bones = []
        for b in self.bones:
            s = b.shape
            shape = PartShape(
                s.kind,
                s.half_length * factor,
                s.radii * factor,
                s.exponent_axial,
                s.exponent_section,
            )
            bones.append(
                Bone(b.name, b.parent, b.offset * factor, shape, b.center * factor, b.axis)
            )
        return Skeleton(tuple(bones))


@dataclass(frozen=True)
class MotionState:
    """Pose of an object at one instant: root joint pose in the world and local rotations."""

    root_position: np.ndarray
    root_rotation: np.ndarray
    local: Mapping[str, np.ndarray]


#: A motion: seconds since the object entered → its state.
Motion = Callable[[float], MotionState]


@dataclass(frozen=True)
class SceneObject:
    """An animated articulated object (a person, a dog, a ball)."""

    name: str
    skeleton: Skeleton
    motion: Motion


@dataclass(frozen=True)
class GroundTruthPart:
    """True state of one rigid part at one instant (mirrors ``vgd_msgs/GroundTruthPart``).

    Attributes:
        id: part id, unique in the scene and stable over frames (its value in label volumes).
        name: human-readable name.
        object_id: index of the object the part belongs to.
        parent_id: id of the parent part in the kinematic tree, ``id`` for a root.
        shape: the solid in the body frame.
        rotation: (3, 3) body → world rotation.
        position: (3,) body-frame origin in the world, metres.
        joint_position: (3,) joint with the parent in the world, metres (a root: its centre).
    """

    id: int
    name: str
    object_id: int
    parent_id: int
    shape: PartShape
    rotation: np.ndarray
    position: np.ndarray
    joint_position: np.ndarray

    def to_body(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points in this part's body frame."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean (N,): world points inside the solid."""
        return self.shape.inside(self.to_body(points))

    def world_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper (3,) corners of a world axis-aligned box enclosing the solid."""
        half = np.abs(self.rotation) @ self.shape.half_extents
        return self.position - half, self.position + half


@dataclass(frozen=True)
class GroundTruthFrame:
    """Ground truth of a scene at one capture instant (mirrors ``vgd_msgs/GroundTruth``).

    Attributes:
        stamp_ns: capture stamp, nanoseconds.
        scene: scene name.
        background_only: only the static background is in view; ``parts`` is then empty.
        parts: every part, ids ascending; a point's true label is the first part containing it.
        frame_id: the world frame.
    """

    stamp_ns: int
    scene: str
    background_only: bool
    parts: tuple[GroundTruthPart, ...]
    frame_id: str = "world"

    @property
    def joints(self) -> tuple[tuple[int, int, np.ndarray], ...]:
        """True joints ``(parent_id, child_id, world position)`` of every non-root part."""
        return tuple(
            (p.parent_id, p.id, p.joint_position) for p in self.parts if p.parent_id != p.id
        )


def pose_object(
    obj: SceneObject, time_s: float
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """World poses of an object's parts at ``time_s``.

    Returns:
        One ``(bone name, body → world rotation, body origin, joint position)`` per bone, in
        tree order (metres, world frame).
    """
    state = obj.motion(time_s)
    frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    out = []
    for bone in obj.skeleton.bones:
        local = state.local.get(bone.name, np.eye(3))
        if bone.parent is None:
            rotation = state.root_rotation @ local
            joint = np.asarray(state.root_position, dtype=float)
        else:
            parent_rot, parent_joint = frames[bone.parent]
            rotation = parent_rot @ local
            joint = parent_joint + parent_rot @ bone.offset
        frames[bone.name] = (rotation, joint)
        body_rot = rotation @ _along(bone.axis)
        centre = joint + rotation @ bone.center
        out.append((bone.name, body_rot, centre, centre if bone.parent is None else joint))
    return out
