"""The synthetic scenes: articulated people, a dog and balls, animated over time.

World frame ``world``: z up, floor at z = 0, metres. Each object's frame has x forward, y left.

Scenes (:data:`SCENES`):

* ``dancer``: an adult (1.75 m) with 15 parts dancing: travelling on a small circle, turning,
  swinging arms, lifting legs alternately.
* ``child_ball``: a child (1.1 m) walking on the spot, and a ball rolling back and forth and
  bouncing beside it.
* ``dog_man``: a man (1.8 m) waving, and a dog (12 parts) trotting on a circle around him.
  16 cameras by default, as in Simas et al.
* ``balls``: three balls moving independently (bouncing, circling), no joints.
* ``standing``: an adult (1.75 m) standing, legs slightly apart (a gap of about 5 cm between
  the thighs) and arms hanging close to the body (2-4 cm from the torso and the hips), swaying
  and shifting a little: the narrow gaps that the visual hull and an ellipsoid fitted across
  them bridge.
* ``protocol``: an adult performing the movement protocol *MovB* of Kakadiaris & Metaxas (1998):
  stand still, tilt head back, lift arms to the side, flex wrists, bend elbows (forearms
  vertical), extend each leg to the side, then to the front, flex the left foot and bend the left
  knee — each movement in its own time slot, so each reveals one articulation.

Human parts (15, ids in this order): pelvis (root), torso, head, left_upper_arm, left_forearm,
left_hand, right_upper_arm, right_forearm, right_hand, left_thigh, left_shank, left_foot,
right_thigh, right_shank, right_foot. Limbs are capsules, torso and pelvis superquadrics. Dog
parts: body, neck, head, tail, then <front|hind>_<left|right>_<upper|lower>. In scenes with
several objects, part names are prefixed ``<object>/`` (single-part objects keep their own name,
e.g. ``ball``).

References:
    I. A. Kakadiaris, D. Metaxas, "Three-dimensional human body model acquisition from multiple
    views", IJCV 30(3), 1998, section 5 (protocol MovB).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vgd_ros.core.synthetic.shapes import PartShape
from vgd_ros.core.synthetic.skeleton import (
    Bone,
    GroundTruthFrame,
    GroundTruthPart,
    MotionState,
    SceneObject,
    Skeleton,
    pose_object,
    rot,
)

__all__ = ["SCENES", "Scene", "build_scene", "dog_skeleton", "human_skeleton"]

_HUMAN_BASE_HEIGHT = 1.78  # top of the head of human_skeleton(1.0 scale), metres
_PELVIS_HEIGHT = 0.98  # root joint height of the unscaled human standing, metres


@dataclass(frozen=True)
class Scene:
    """An animated scene.

    Attributes:
        name: scene name.
        objects: the objects, in part-id order.
        cameras: default number of cameras.
        frames: default number of frames with the objects in view.
        center: (3,) centre of the capture volume, world frame, metres.
        radius: radius of a sphere enclosing all motion, metres (cameras are aimed to see it).
    """

    name: str
    objects: tuple[SceneObject, ...]
    cameras: int
    frames: int
    center: np.ndarray
    radius: float

    def part_names(self) -> list[str]:
        """Names of all parts in id order."""
        names = []
        several = len(self.objects) > 1
        for obj in self.objects:
            for bone in obj.skeleton.bones:
                if len(obj.skeleton.bones) == 1:
                    names.append(obj.name)
                else:
                    names.append(f"{obj.name}/{bone.name}" if several else bone.name)
        return names

    def ground_truth(
        self, time_s: float, *, stamp_ns: int, background_only: bool = False
    ) -> GroundTruthFrame:
        """The true state at ``time_s`` seconds after the objects entered (no parts if
        ``background_only``)."""
        if background_only:
            return GroundTruthFrame(stamp_ns, self.name, True, ())
        names = self.part_names()
        parts: list[GroundTruthPart] = []
        for object_id, obj in enumerate(self.objects):
            ids = {b.name: len(parts) + i for i, b in enumerate(obj.skeleton.bones)}
            for bone, (_, rotation, centre, joint) in zip(
                obj.skeleton.bones, pose_object(obj, time_s)
            ):
                pid = ids[bone.name]
                parent = pid if bone.parent is None else ids[bone.parent]
                parts.append(
                    GroundTruthPart(
                        pid, names[pid], object_id, parent, bone.shape, rotation, centre, joint
                    )
                )
        return GroundTruthFrame(stamp_ns, self.name, False, tuple(parts))


def human_skeleton(height: float = 1.75) -> Skeleton:
    """An adult body of ``height`` metres, 15 parts, standing with the root (pelvis) joint at
    the origin of its frame."""
    sq = PartShape.superquadric
    bones = [
        Bone("pelvis", None, np.zeros(3), sq((0.10, 0.16, 0.11), 0.6, 0.7), np.zeros(3)),
        Bone(
            "torso",
            "pelvis",
            np.array([0.0, 0.0, 0.08]),
            sq((0.24, 0.165, 0.11), 0.5, 0.7),
            np.array([0.0, 0.0, 0.24]),
        ),
        Bone(
            "head",
            "torso",
            np.array([0.0, 0.0, 0.47]),
            PartShape.capsule(0.06, 0.10, 0.085, 0.095),
            np.array([0.0, 0.0, 0.12]),
        ),
    ]
    for side, sy in (("left", 1.0), ("right", -1.0)):
        bones += [
            Bone.limb(
                f"{side}_upper_arm", "torso", (0.0, sy * 0.16, 0.40), (0, 0, -1), 0.30, 0.05
            ),
            Bone.limb(
                f"{side}_forearm", f"{side}_upper_arm", (0, 0, -0.30), (0, 0, -1), 0.26, 0.04
            ),
            Bone.limb(
                f"{side}_hand",
                f"{side}_forearm",
                (0, 0, -0.26),
                (0, 0, -1),
                0.14,
                0.035,
                radius_y=0.02,
                radius_z=0.045,
            ),
        ]
    for side, sy in (("left", 1.0), ("right", -1.0)):
        bones += [
            Bone.limb(f"{side}_thigh", "pelvis", (0.0, sy * 0.095, -0.05), (0, 0, -1), 0.43, 0.07),
            Bone.limb(f"{side}_shank", f"{side}_thigh", (0, 0, -0.43), (0, 0, -1), 0.42, 0.05),
            Bone(
                f"{side}_foot",
                f"{side}_shank",
                np.array([0.0, 0.0, -0.42]),
                PartShape.capsule(0.16, 0.04, 0.045, 0.035),
                np.array([0.06, 0.0, -0.045]),
                np.array([1.0, 0.0, 0.0]),
            ),
        ]
    return Skeleton(tuple(bones)).scaled(height / _HUMAN_BASE_HEIGHT)


def dog_skeleton() -> Skeleton:
    """A medium dog (back at ~0.6 m), 12 parts, root (body centre) at its frame's origin."""
    bones = [
        Bone(
            "body",
            None,
            np.zeros(3),
            PartShape.superquadric((0.32, 0.12, 0.14), 0.6, 0.9),
            np.zeros(3),
            np.array([1.0, 0.0, 0.0]),
        ),
        Bone.limb("neck", "body", (0.27, 0.0, 0.07), (1, 0, 1), 0.16, 0.055),
        Bone.limb("head", "neck", (0.113, 0.0, 0.113), (1, 0, -0.3), 0.16, 0.07),
        Bone.limb("tail", "body", (-0.30, 0.0, 0.06), (-1, 0, 1), 0.26, 0.025),
    ]
    for end, sx in (("front", 0.23), ("hind", -0.23)):
        for side, sy in (("left", 0.075), ("right", -0.075)):
            name = f"{end}_{side}"
            bones += [
                Bone.limb(f"{name}_upper", "body", (sx, sy, -0.06), (0, 0, -1), 0.21, 0.045),
                Bone.limb(
                    f"{name}_lower", f"{name}_upper", (0, 0, -0.21), (0, 0, -1), 0.20, 0.035
                ),
            ]
    return Skeleton(tuple(bones))


# --- motions ------------------------------------------------------------------------------


def _smooth(u: float) -> float:
    """Smooth step from 0 (u <= 0) to 1 (u >= 1)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3 - 2 * u)


def _bump(u: float) -> float:
    """0 → 1 → 0 over u in [0, 1], zero outside."""
    return math.sin(math.pi * u) ** 2 if 0.0 <= u <= 1.0 else 0.0


def _human_local(
    *,
    head_pitch: float = 0.0,
    head_yaw: float = 0.0,
    torso_yaw: float = 0.0,
    abduct: tuple[float, float] = (10.0, 10.0),
    flex: tuple[float, float] = (0, 0),
    elbow: tuple[float, float] = (0, 0),
    elbow_up: tuple[float, float] = (0, 0),
    wrist: tuple[float, float] = (0, 0),
    hip_side: tuple[float, float] = (0, 0),
    hip_front: tuple[float, float] = (0, 0),
    knee: tuple[float, float] = (0, 0),
    ankle: tuple[float, float] = (0, 0),
) -> dict[str, np.ndarray]:
    """Local rotations of a human from anatomical angles in degrees, (left, right) pairs.

    Positive angles: head pitch tilts back, abduct lifts an arm to the side, flex lifts it to the
    front, elbow bends the forearm forward, elbow_up bends it upward about the forward axis
    (forearm vertical when the arm is horizontal to the side), wrist flexes the hand down
    (arm horizontal), hip_side/hip_front move a leg to the side/front, knee bends backward,
    ankle lifts the toes.
    """
    local = {
        "head": rot("z", head_yaw) @ rot("y", -head_pitch),
        "torso": rot("z", torso_yaw),
    }
    for i, (side, s) in enumerate((("left", 1.0), ("right", -1.0))):
        local[f"{side}_upper_arm"] = rot("x", s * abduct[i]) @ rot("y", -flex[i])
        local[f"{side}_forearm"] = rot("x", s * elbow_up[i]) @ rot("y", -elbow[i])
        local[f"{side}_hand"] = rot("x", -s * wrist[i])
        local[f"{side}_thigh"] = rot("x", s * hip_side[i]) @ rot("y", -hip_front[i])
        local[f"{side}_shank"] = rot("y", knee[i])
        local[f"{side}_foot"] = rot("y", -ankle[i])
    return local


def _dancer(height: float) -> Callable[[float], MotionState]:
    s = height / _HUMAN_BASE_HEIGHT

    def motion(t: float) -> MotionState:
        w = 2 * math.pi
        beat = w * t / 1.2
        lift_l = max(0.0, math.sin(beat))
        lift_r = max(0.0, -math.sin(beat))
        root = np.array(
            [0.25 * math.cos(w * t / 4), 0.25 * math.sin(w * t / 4), _PELVIS_HEIGHT * s]
        )
        local = _human_local(
            head_pitch=10 * math.sin(2 * beat),
            torso_yaw=20 * math.sin(beat),
            abduct=(50 + 40 * math.sin(beat), 50 - 40 * math.sin(beat)),
            flex=(15 * math.cos(beat), -15 * math.cos(beat)),
            elbow=(30 + 30 * math.cos(beat), 30 - 30 * math.cos(beat)),
            hip_front=(35 * lift_l, 35 * lift_r),
            knee=(60 * lift_l, 60 * lift_r),
            ankle=(10 * lift_l, 10 * lift_r),
        )
        return MotionState(root, rot("z", 45 * math.sin(w * t / 3)), local)

    return motion


def _walker(
    height: float, position: tuple[float, float], heading: float, wave: bool = False
) -> Callable[[float], MotionState]:
    s = height / _HUMAN_BASE_HEIGHT

    def motion(t: float) -> MotionState:
        phase = 2 * math.pi * t / 1.0
        swing = math.sin(phase)
        lift_l, lift_r = max(0.0, swing), max(0.0, -swing)
        right_abduct = 140 + 15 * math.sin(2 * phase) if wave else 10 + 5 * lift_l
        right_elbow_up = 30 + 30 * math.sin(2 * phase) if wave else 0.0
        local = _human_local(
            head_yaw=30 * math.sin(2 * math.pi * t / 6),
            abduct=(10.0, right_abduct),
            flex=(-25 * swing, 0.0 if wave else 25 * swing),
            elbow=(20 + 10 * swing, 0.0 if wave else 20 - 10 * swing),
            elbow_up=(0.0, right_elbow_up),
            hip_front=(25 * lift_l, 25 * lift_r),
            knee=(45 * lift_l, 45 * lift_r),
        )
        root = np.array([position[0], position[1], _PELVIS_HEIGHT * s])
        return MotionState(root, rot("z", heading), local)

    return motion


def _protocol(height: float, duration: float) -> Callable[[float], MotionState]:
    s = height / _HUMAN_BASE_HEIGHT
    slots = 10  # still, head, arms, wrists, elbows, L side, R side, L front, R front, L flex
    slot = duration / slots

    def motion(t: float) -> MotionState:
        def u(k: int) -> float:
            return (t - k * slot) / slot

        arms = 10 + 80 * _smooth(u(2))  # from the 10 degree rest pose to horizontal
        flex_l = _bump(u(9))
        local = _human_local(
            head_pitch=40 * _bump(u(1)),
            abduct=(arms, arms),
            wrist=(60 * _bump(u(3)),) * 2,
            elbow_up=(90 * _bump(u(4)),) * 2,
            hip_side=(35 * _bump(u(5)), 35 * _bump(u(6))),
            hip_front=(40 * _bump(u(7)) + 20 * flex_l, 40 * _bump(u(8))),
            knee=(80 * flex_l, 0.0),
            ankle=(25 * _bump(min(1.0, 2 * u(9))) if u(9) >= 0 else 0.0, 0.0),
        )
        return MotionState(np.array([0.0, 0.0, _PELVIS_HEIGHT * s]), np.eye(3), local)

    return motion


def _standing(height: float) -> Callable[[float], MotionState]:
    s = height / _HUMAN_BASE_HEIGHT

    def motion(t: float) -> MotionState:
        sway = math.sin(2 * math.pi * t / 3.0)
        swing = math.sin(2 * math.pi * t / 2.5)
        # Upper arms 15° out and forearms 15° back in: the forearms hang vertical beside the
        # hips, 3-4 cm from the pelvis and the torso, the upper arms 2-3 cm at the elbows.
        local = _human_local(
            head_yaw=12 * math.sin(2 * math.pi * t / 4.0),
            head_pitch=4 * swing,
            torso_yaw=4 * sway,
            abduct=(15.0 + 1.5 * sway, 15.0 - 1.5 * sway),
            elbow_up=(-15.0, -15.0),
            flex=(6 * swing, -6 * swing),
            elbow=(8 + 4 * swing, 8 - 4 * swing),
            hip_side=(2.0, 2.0),
            knee=(3 + 3 * max(0.0, sway), 3 + 3 * max(0.0, -sway)),
        )
        root = np.array([0.0, 0.02 * sway, _PELVIS_HEIGHT * s - 0.005 * abs(sway)])
        # A slow quarter turn back and forth: the cameras see the gaps from changing angles.
        return MotionState(root, rot("z", 20 * math.sin(2 * math.pi * t / 6.0)), local)

    return motion


def _dog(radius: float, period: float) -> Callable[[float], MotionState]:
    def motion(t: float) -> MotionState:
        angle = 2 * math.pi * t / period
        root = np.array([radius * math.cos(angle), radius * math.sin(angle), 0.47])
        trot = 2 * math.pi * t / 0.6
        local: dict[str, np.ndarray] = {
            "tail": rot("x", 25 * math.sin(2 * trot)),
            "head": rot("y", 8 * math.sin(trot)),
        }
        for name, phase in (
            ("front_left", 0.0),
            ("hind_right", 0.0),
            ("front_right", math.pi),
            ("hind_left", math.pi),
        ):
            a = math.sin(trot + phase)
            local[f"{name}_upper"] = rot("y", -25 * a)
            bend = 35 * max(0.0, a)
            local[f"{name}_lower"] = rot("y", bend if name.startswith("front") else -bend)
        # heading = tangent of the (counter-clockwise) circle
        return MotionState(root, rot("z", math.degrees(angle) + 90), local)

    return motion


def _ball(path: Callable[[float], np.ndarray], radius: float) -> Callable[[float], MotionState]:
    def motion(t: float) -> MotionState:
        p = path(t)
        # Roll without slipping: rotation angle = distance travelled / radius, about the axis
        # horizontal and normal to the motion (estimated from a short finite difference).
        ahead = path(t + 1e-3)
        v = (ahead - p)[:2]
        speed = float(np.linalg.norm(v))
        rolled = np.eye(3)
        if speed > 0:
            axis = np.array([-v[1], v[0], 0.0]) / speed
            distance = _path_length(path, t)
            rolled = Rotation.from_rotvec(axis * distance / radius).as_matrix()
        return MotionState(p, rolled, {})

    return motion


def _path_length(path: Callable[[float], np.ndarray], t: float) -> float:
    """Horizontal distance travelled along ``path`` from 0 to ``t`` (trapezoid, 100 steps)."""
    ts = np.linspace(0.0, t, 101)
    pts = np.array([path(x)[:2] for x in ts])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def _ball_object(name: str, radius: float, path: Callable[[float], np.ndarray]) -> SceneObject:
    bone = Bone("ball", None, np.zeros(3), PartShape.sphere(radius), np.zeros(3))
    return SceneObject(name, Skeleton((bone,)), _ball(path, radius))


def build_scene(name: str, *, duration: float | None = None) -> Scene:
    """The scene ``name`` (one of :data:`SCENES`).

    Args:
        name: scene name.
        duration: seconds the objects are in view; timed choreographies (``protocol``) are
            fitted into it. Defaults to the scene's default frames at 30 fps.

    Raises:
        ValueError: unknown scene name.
    """
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r} (scenes: {', '.join(SCENES)})")
    defaults = {
        "dancer": 36,
        "child_ball": 36,
        "dog_man": 36,
        "balls": 30,
        "protocol": 150,
        "standing": 36,
    }
    frames = defaults[name]
    duration = frames / 30.0 if duration is None else duration
    if name == "dancer":
        objects = (SceneObject("dancer", human_skeleton(1.75), _dancer(1.75)),)
        return Scene(name, objects, 8, frames, np.array([0.0, 0.0, 0.95]), 1.25)
    if name == "protocol":
        objects = (SceneObject("person", human_skeleton(1.75), _protocol(1.75, duration)),)
        return Scene(name, objects, 8, frames, np.array([0.0, 0.0, 0.95]), 1.2)
    if name == "standing":
        objects = (SceneObject("person", human_skeleton(1.75), _standing(1.75)),)
        return Scene(name, objects, 8, frames, np.array([0.0, 0.0, 0.95]), 1.1)
    if name == "child_ball":
        r = 0.11

        def roll(t: float) -> np.ndarray:
            return np.array(
                [
                    0.9 * math.sin(2 * math.pi * t / 4),
                    0.75,
                    r + 0.25 * abs(math.sin(2 * math.pi * t / 0.8)),
                ]
            )

        objects = (
            SceneObject("child", human_skeleton(1.1), _walker(1.1, (-0.1, -0.15), 0.0)),
            _ball_object("ball", r, roll),
        )
        return Scene(name, objects, 8, frames, np.array([0.0, 0.2, 0.55]), 1.35)
    if name == "dog_man":
        objects = (
            SceneObject("man", human_skeleton(1.8), _walker(1.8, (0.0, 0.0), 0.0, wave=True)),
            SceneObject("dog", dog_skeleton(), _dog(1.25, 6.0)),
        )
        return Scene(name, objects, 16, frames, np.array([0.0, 0.0, 0.9]), 1.95)
    balls = (
        _ball_object(
            "ball_0",
            0.15,
            lambda t: np.array([0.0, 0.0, 0.15 + 0.5 * abs(math.sin(2 * math.pi * t / 1.4))]),
        ),
        _ball_object(
            "ball_1",
            0.10,
            lambda t: np.array(
                [0.9 * math.cos(2 * math.pi * t / 3), 0.9 * math.sin(2 * math.pi * t / 3), 0.10]
            ),
        ),
        _ball_object(
            "ball_2",
            0.12,
            lambda t: np.array(
                [
                    -0.45 * math.cos(2 * math.pi * t / 2),
                    -0.45 * math.sin(2 * math.pi * t / 2),
                    0.12 + 0.2 * abs(math.sin(2 * math.pi * t / 0.9)),
                ]
            ),
        ),
    )
    return Scene(name, balls, 8, frames, np.array([0.0, 0.0, 0.35]), 1.2)


#: Scene names accepted by :func:`build_scene` and ``vgd synth``.
SCENES: tuple[str, ...] = ("dancer", "child_ball", "dog_man", "balls", "protocol", "standing")
