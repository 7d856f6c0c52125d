#!/usr/bin/env python3
"""A downstream tracker: the graph's model, ellipsoids and joints of each frame, paired by stamp.

Run it beside the graph, on the same ROS domain and in the same namespace::

    .venv/bin/python examples/tracker_client.py                       # graph in the root namespace
    .venv/bin/python examples/tracker_client.py --ros-args -r __ns:=/lab

and it prints, per frame, the model's parts (each with the ids of the frame's ellipsoids it
explains, and whether it is still tentative), its connections with their joint centres, and the
decomposition's joints.

QoS: ``loose_limbed_model`` is latched (reliable, transient local, depth 1), so it is subscribed
with transient-local durability too: a tracker that joins late gets the latest model at once
(with the default, volatile, profile it would wait for the next). ``ellipsoids`` and ``joints``
are reliable and volatile. The three outputs of one frame carry the same ``header.stamp``, the
capture stamp of its images, which is what pairs them here. A frame whose three outputs do not
all arrive (the latest model received on joining, whose ellipsoids were published before) is
dropped once ``max_pending`` newer frames are waiting.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from vgd_msgs.msg import EllipsoidArray, JointArray, LooseLimbedModel

# Deeper than the publisher's 1 so that a slow callback does not lose models; durability and
# reliability are what must match the latched publisher.
MODEL_QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


@dataclass(frozen=True)
class Frame:
    """The graph's outputs of one capture instant."""

    stamp_ns: int
    model: LooseLimbedModel
    ellipsoids: EllipsoidArray
    joints: JointArray


def stamp_ns(msg: LooseLimbedModel | EllipsoidArray | JointArray) -> int:
    """The capture stamp of an output, nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class TrackerClient(Node):
    """Subscribes to the three outputs and calls ``on_frame`` with each complete frame."""

    def __init__(
        self,
        on_frame: Callable[[Frame], None],
        *,
        context: Context | None = None,
        max_pending: int = 30,
    ) -> None:
        super().__init__("tracker_client", context=context)
        self.on_frame = on_frame
        self.max_pending = max_pending
        #: The newest model received (also the one latched before this node joined).
        self.latest_model: LooseLimbedModel | None = None
        self._pending: dict[int, dict[str, object]] = {}
        self.subscriptions_by_topic = {
            "loose_limbed_model": self.create_subscription(
                LooseLimbedModel, "loose_limbed_model", self._on_model, MODEL_QOS
            ),
            "ellipsoids": self.create_subscription(
                EllipsoidArray, "ellipsoids", lambda m: self._add("ellipsoids", m), OUTPUT_QOS
            ),
            "joints": self.create_subscription(
                JointArray, "joints", lambda m: self._add("joints", m), OUTPUT_QOS
            ),
        }

    def _on_model(self, msg: LooseLimbedModel) -> None:
        if self.latest_model is None or stamp_ns(msg) >= stamp_ns(self.latest_model):
            self.latest_model = msg
        self._add("model", msg)

    def _add(self, kind: str, msg: LooseLimbedModel | EllipsoidArray | JointArray) -> None:
        stamp = stamp_ns(msg)
        outputs = self._pending.setdefault(stamp, {})
        outputs[kind] = msg
        if len(outputs) == 3:
            del self._pending[stamp]
            self.on_frame(Frame(stamp, outputs["model"], outputs["ellipsoids"], outputs["joints"]))
        while len(self._pending) > self.max_pending:
            del self._pending[min(self._pending)]


def describe(frame: Frame) -> str:
    """A few lines on a frame: the model's parts (with the frame's ellipsoids each explains) and
    connections, the decomposition's joints."""
    model = frame.model
    lines = [
        f"{frame.stamp_ns / 1e9:.6f} s: {len(model.parts)} parts "
        f"{[part.id for part in model.parts]}, {len(frame.ellipsoids.ellipsoids)} ellipsoids"
    ]
    for part in model.parts:
        status = " (tentative)" if part.tentative else ""
        lines.append(f"  part {part.id}{status}: ellipsoids {list(part.ellipsoid_ids)}")
    for c in model.connections:
        p = c.joint_world
        lines.append(
            f"  connection {c.part_a}-{c.part_b} at ({p.x:.3f}, {p.y:.3f}, {p.z:.3f}) m, "
            f"probability {c.probability:.2f}"
        )
    for j in frame.joints.joints:
        p = j.position
        lines.append(
            f"  joint of ellipsoids {j.ellipsoid_a}-{j.ellipsoid_b} at "
            f"({p.x:.3f}, {p.y:.3f}, {p.z:.3f}) m"
        )
    return "\n".join(lines)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = TrackerClient(lambda frame: print(describe(frame), flush=True))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
