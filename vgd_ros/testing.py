"""A launch-free test harness: the node graph in-process, a bag replayed into it through DDS.

Usage (pytest)::

    def test_graph(tmp_path):
        with GraphHarness(domain_id=42) as graph:
            outputs = graph.replay(bag_path)
        assert outputs.ellipsoids  # {stamp_ns: EllipsoidArray}

The harness owns an rclpy Context on its own domain id and a single-threaded executor spinning the
nodes of :mod:`vgd_ros.graph`. It replays the bag's rig calibration (latched) and its images
through a publisher node with the recorded (sensor-data) QoS, after the subscriptions have
matched, one capture instant at a time: it waits until the graph has taken every image of an
instant, and for a frame with the object in view until the model of that frame came out. The
replay is therefore lossless and deterministic even though the image topics are best-effort.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image, PointCloud2
from vgd_msgs.msg import EllipsoidArray, JointArray, LooseLimbedModel, RigCalibration

from vgd_ros.config import DEFAULT_CONFIG
from vgd_ros.conversions.camera import rig_from_msg, time_to_ns
from vgd_ros.graph import create_nodes
from vgd_ros.io.bag import BagReader
from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS

__all__ = ["GraphHarness", "GraphOutputs"]


@dataclass
class GraphOutputs:
    """What the graph published, by capture stamp (ns)."""

    ellipsoids: dict[int, EllipsoidArray] = field(default_factory=dict)
    joints: dict[int, JointArray] = field(default_factory=dict)
    models: dict[int, LooseLimbedModel] = field(default_factory=dict)
    #: The model's ``part_voxels`` (empty when its ``part_voxels`` parameter is off).
    part_voxels: dict[int, PointCloud2] = field(default_factory=dict)


class GraphHarness:
    """The whole node graph in this process, on its own ROS domain."""

    def __init__(
        self, *, domain_id: int, config: Path = DEFAULT_CONFIG, timeout_s: float = 60.0
    ) -> None:
        self.domain_id = domain_id
        self.config = config
        self.timeout_s = timeout_s
        self.outputs = GraphOutputs()
        self._lock = threading.Lock()

    def __enter__(self) -> GraphHarness:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.nodes = create_nodes(self.context, config=self.config)
        self.ingest = self.nodes[0]
        self.player = rclpy.create_node("harness_player", context=self.context)
        self.probe = rclpy.create_node("harness_probe", context=self.context)
        for topic, cls, store in (
            ("ellipsoids", EllipsoidArray, self.outputs.ellipsoids),
            ("joints", JointArray, self.outputs.joints),
            ("loose_limbed_model", LooseLimbedModel, self.outputs.models),
            ("part_voxels", PointCloud2, self.outputs.part_voxels),
        ):
            qos = LATCHED_QOS if topic == "loose_limbed_model" else RELIABLE_QOS
            self.probe.create_subscription(cls, topic, lambda m, s=store: self._store(s, m), qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in (*self.nodes, self.player, self.probe):
            self.executor.add_node(node)
        self._spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self._spinner.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.executor.shutdown()
        for node in (*self.nodes, self.player, self.probe):
            node.destroy_node()
        self.context.try_shutdown()
        self._spinner.join(timeout=5)

    def _store(self, store: dict[int, Any], msg: Any) -> None:
        with self._lock:
            store[time_to_ns(msg.header.stamp)] = msg

    def _wait(self, condition, what: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"harness: timed out waiting for {what}")
            time.sleep(0.005)

    def replay(self, bag_path: str | Path) -> GraphOutputs:
        """Replay a bag's calibration and images into the graph; return everything it output."""
        with BagReader(bag_path) as bag:
            calibration = next(msg for _, msg in bag.read(["rig_calibration"]))
            rig, _, background_until = rig_from_msg(calibration)
            cal_pub = self.player.create_publisher(RigCalibration, "rig_calibration", LATCHED_QOS)
            cal_pub.publish(calibration)
            self._wait(lambda: self.ingest.stage is not None, "the calibration to be taken")
            pubs = {
                f"{c}/image_raw": self.player.create_publisher(Image, f"{c}/image_raw", SENSOR_QOS)
                for c in rig.names
            }
            for pub in pubs.values():
                self._wait(lambda p=pub: p.get_subscription_count() > 0, "image subscriptions")
            instants: dict[int, list[tuple[str, Image]]] = defaultdict(list)
            for message, image in bag.read(pubs):
                instants[time_to_ns(image.header.stamp)].append((message.topic, image))
        expected = dict.fromkeys(rig.names, 0)
        for stamp in sorted(instants):
            for topic, image in instants[stamp]:
                pubs[topic].publish(image)
                expected[topic.split("/")[0]] += 1
            self._wait(
                lambda: all(self.ingest.received.get(c, 0) >= n for c, n in expected.items()),
                f"the images of {stamp} ns",
            )
            if stamp >= background_until:
                self._wait(lambda s=stamp: s in self.outputs.models, f"the model of {stamp} ns")
                if self.nodes[-1].settings.part_voxels:
                    self._wait(
                        lambda s=stamp: s in self.outputs.part_voxels,
                        f"the part voxels of {stamp} ns",
                    )
        return self.outputs
