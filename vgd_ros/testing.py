"""A launch-free test harness: the node graph in-process, a bag replayed into it through DDS.

Usage (pytest)::

    def test_graph(tmp_path):
        with GraphHarness(domain_id=42) as graph:
            outputs = graph.replay(bag_path)
        assert outputs.ellipsoids  # {stamp_ns: EllipsoidArray}

A node of your own (a tracker) joins with ``graph.add_node(MyNode(context=graph.context))``
before the replay.

The harness owns an rclpy Context on its own domain id and a single-threaded executor spinning the
nodes of :mod:`vgd_ros.graph`. It replays the bag's rig calibration (latched) and its images
through a publisher node with the recorded (sensor-data) QoS, after the subscriptions have
matched, one capture stamp at a time: it waits until the graph has taken every image of that
stamp, and then until every silhouette set camera_ingest has formed so far (with the object in
view) has come out as a model. At the end it waits for camera_ingest's idle flush, which emits
the sets the synchronizer still holds (with ``idle_flush_s`` 0 in the config those last sets
never come out, live or here). So the replay is lossless and deterministic even though
the image topics are best-effort, and it takes bags with per-camera jitter or dropped images,
whose sets the synchronizer forms from several stamps or from fewer cameras.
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
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, PointCloud2
from vgd_msgs.msg import (
    EllipsoidArray,
    JointArray,
    LooseLimbedModel,
    MultiViewSilhouettes,
    RigCalibration,
)

from vgd_ros.config import DEFAULT_CONFIG
from vgd_ros.conversions.camera import rig_from_msg, time_to_ns
from vgd_ros.errors import BagError
from vgd_ros.graph import create_nodes
from vgd_ros.io.bag import BagReader
from vgd_ros.nodes.common import LATCHED_QOS, SENSOR_QOS, SpinThread

__all__ = ["GraphHarness", "GraphOutputs"]

_PROBE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
_PROBE_LATCHED_QOS = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@dataclass
class GraphOutputs:
    """What the graph published, by capture stamp (ns)."""

    #: camera_ingest's synchronized sets.
    silhouettes: dict[int, MultiViewSilhouettes] = field(default_factory=dict)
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
        self.added: list[Node] = []
        self._lock = threading.Lock()

    def __enter__(self) -> GraphHarness:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.nodes = create_nodes(self.context, config=self.config)
        self.ingest = self.nodes[0]
        self.player = rclpy.create_node("harness_player", context=self.context)
        self.probe = rclpy.create_node("harness_probe", context=self.context)
        for topic, cls, store in (
            ("silhouettes", MultiViewSilhouettes, self.outputs.silhouettes),
            ("ellipsoids", EllipsoidArray, self.outputs.ellipsoids),
            ("joints", JointArray, self.outputs.joints),
            ("loose_limbed_model", LooseLimbedModel, self.outputs.models),
            ("part_voxels", PointCloud2, self.outputs.part_voxels),
        ):
            # Deep enough that no output of a frame is lost behind the next (the model's latched
            # QoS keeps only the last one).
            qos = _PROBE_LATCHED_QOS if topic == "loose_limbed_model" else _PROBE_QOS
            self.probe.create_subscription(cls, topic, lambda m, s=store: self._store(s, m), qos)
        self._spinner = SpinThread(
            SingleThreadedExecutor(context=self.context), (*self.nodes, self.player, self.probe)
        )
        self.executor = self._spinner.executor
        self._spinner.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        # The spinning thread must be out of its wait before the nodes go: it holds their
        # handles in a wait set (destroying them under it raises in that thread).
        self._spinner.stop()
        for node in (*self.nodes, self.player, self.probe, *self.added):
            node.destroy_node()
        self.context.try_shutdown()

    def add_node(self, node: Node) -> Node:
        """Spin a node of your own (created in :attr:`context`) with the graph, e.g. a tracker
        subscribing to its outputs; :meth:`replay` waits for its subscriptions to match too, and
        the harness destroys it on exit."""
        self.added.append(node)
        self.executor.add_node(node)
        return node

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
            if "rig_calibration" not in bag.topics():
                raise BagError(f"bag {str(bag_path)!r} has no rig_calibration to replay")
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
            self._wait_matched()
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
            self._wait_for_frames(background_until)
        if self.ingest.settings.idle_flush_s > 0:
            self._wait(lambda: not self.ingest.holds_images, "camera_ingest's idle flush")
            self._wait_for_frames(background_until)
        return self.outputs

    def _wait_matched(self) -> None:
        """Until every publisher of the graph has matched every subscription to its topic here:
        a message written before its reader matched is lost (a set whose model never comes)."""
        readers: dict[str, int] = defaultdict(int)
        for node in (*self.nodes, self.probe, *self.added):
            for sub in node.subscriptions:
                readers[sub.topic_name] += 1
        for node in self.nodes:
            for pub in node.publishers:
                want = readers.get(pub.topic_name, 0)
                self._wait(
                    lambda p=pub, w=want: p.get_subscription_count() >= w,
                    f"{pub.topic_name} to match its {want} subscriptions",
                )

    def _wait_for_frames(self, background_until: int) -> None:
        """Until every set camera_ingest published so far, past the background frames and with
        cameras enough for the fusion, has come out of the model node (and as part voxels, when
        it publishes them)."""
        published = self.ingest.sets_published
        self._wait(lambda: len(self.outputs.silhouettes) >= published, "the silhouette sets")
        # A partial set too thin for the fusion to fill a voxel is left out there (its "thin
        # sets"): no model comes of it.
        fusion = next(n.fusion for n in self.nodes if n.get_name() == "occupancy_fusion")
        with self._lock:
            frames = [
                s
                for s, msg in self.outputs.silhouettes.items()
                if s >= background_until and fusion.can_fill(len(msg.camera_names))
            ]
        outputs = [("model", self.outputs.models)]
        if self.nodes[-1].settings.part_voxels:
            outputs.append(("part voxels", self.outputs.part_voxels))
        for stamp in frames:
            for what, store in outputs:
                self._wait(lambda s=stamp, d=store: s in d, f"the {what} of {stamp} ns")
