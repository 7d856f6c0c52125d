"""Recording live topics into a bag (``vgd record``): raw CDR, the publishers' QoS, receive time.

A requested topic is subscribed as soon as the graph shows a publisher for it (the type comes
from the graph, so nothing is configured by hand), with ``raw=True``: the serialized CDR is
written as received, never deserialized. The subscription's QoS matches every publisher seen at
that moment (:func:`~vgd_ros.io.qos.adapt_qos`), with a deep queue so that a best-effort stream
is not thinned by a momentarily busy recorder; the bag records what the publishers offered, so
``vgd play`` of the bag republishes a latched topic as latched and a sensor stream as best-effort.
Each message's log time is its receive time on the system clock, as ``ros2 bag record`` does.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.subscription import Subscription
from rosbags.typesys.base import TypesysError

from vgd_ros.errors import BagError
from vgd_ros.io.bag import BagWriter, message_class
from vgd_ros.io.qos import adapt_qos, describe_qos, qos_from_rclpy, settle_history

__all__ = ["DEFAULT_QUEUE_DEPTH", "RecordedTopic", "TopicRecorder"]

#: Messages a subscription may hold before the recorder takes them.
DEFAULT_QUEUE_DEPTH = 100
#: How often the graph is searched for requested topics that have not appeared yet.
DISCOVERY_PERIOD_S = 0.5


@dataclass
class RecordedTopic:
    """A topic being recorded: its name in the bag, type, recorded QoS and what came in."""

    name: str
    msgtype: str
    qos: str
    messages: int = 0
    bytes: int = 0


class TopicRecorder:
    """Subscribes raw to the requested topics as they appear; writes each message to ``writer``.

    Args:
        node: the node that subscribes.
        writer: an open bag writer; only the thread spinning ``node`` writes to it.
        topics: topic names as the user gave them (relative names resolve in the node's
            namespace); the bag uses these names.
        queue_depth: depth of each subscription's queue (at least the publishers' depth).
        note: called with one line for what the user should know (a type that cannot be
            recorded, a topic with several types).
    """

    def __init__(
        self,
        node: Node,
        writer: BagWriter,
        topics: Sequence[str],
        *,
        queue_depth: int = DEFAULT_QUEUE_DEPTH,
        note: Callable[[str], None] = lambda line: None,
    ) -> None:
        if not topics:
            raise BagError("no topic to record (give --topics)")
        if queue_depth < 1:
            raise BagError(f"queue depth must be >= 1, got {queue_depth!r}")
        self.node = node
        self.writer = writer
        self.queue_depth = queue_depth
        self.note = note
        self.wanted = {node.resolve_topic_name(t): t for t in topics}
        self.recorded: dict[str, RecordedTopic] = {}
        self._skipped: set[str] = set()
        self._subscriptions: list[Subscription] = []

    @property
    def missing(self) -> list[str]:
        """Requested topics that have not had a publisher yet."""
        return [
            name
            for resolved, name in self.wanted.items()
            if name not in self.recorded and resolved not in self._skipped
        ]

    def discover(self) -> list[RecordedTopic]:
        """Subscribe to the requested topics that now have a publisher; return those added."""
        added = []
        for resolved, types in self.node.get_topic_names_and_types():
            name = self.wanted.get(resolved)
            if name is None or name in self.recorded or resolved in self._skipped:
                continue
            publishers = self.node.get_publishers_info_by_topic(resolved)
            if not publishers:
                continue  # only subscribers so far: no QoS to match yet
            msgtype = types[0]
            if len(types) > 1:
                self.note(f"{name}: several types {types}, recording {msgtype}")
            offered = [p.qos_profile for p in publishers]
            recorded_qos = settle_history(offered[0]) if len(offered) == 1 else adapt_qos(offered)
            try:
                cls = message_class(msgtype)
                self.writer.add_topic(name, msgtype, qos_from_rclpy(recorded_qos))
            except (BagError, TypesysError) as err:
                self._skipped.add(resolved)
                self.note(f"{name}: cannot record type {msgtype} ({err})")
                continue
            topic = RecordedTopic(name, msgtype, describe_qos(recorded_qos))
            self.recorded[name] = topic
            self._subscriptions.append(
                self.node.create_subscription(
                    cls,
                    resolved,
                    partial(self._write, topic),
                    adapt_qos(offered, min_depth=self.queue_depth),
                    raw=True,
                )
            )
            added.append(topic)
        return added

    def _write(self, topic: RecordedTopic, data: bytes) -> None:
        self.writer.write_raw(topic.name, time.time_ns(), data)
        topic.messages += 1
        topic.bytes += len(data)

    def spin(
        self,
        executor: Executor,
        stop: Callable[[], bool],
        *,
        on_added: Callable[[RecordedTopic], None] | None = None,
        on_tick: Callable[[], None] | None = None,
    ) -> None:
        """Record until ``stop()`` is true, looking for new topics every half second.

        ``executor`` must hold :attr:`node`; it is spun in the calling thread in short steps, so
        a ``stop`` set from a signal handler ends the loop within a tenth of a second. Messages
        already received when it stops are still written.
        """
        next_discovery = 0.0
        while not stop():
            now = time.monotonic()
            if now >= next_discovery:
                for topic in self.discover():
                    if on_added is not None:
                        on_added(topic)
                next_discovery = now + DISCOVERY_PERIOD_S
            executor.spin_once(timeout_sec=0.05)
            # A quiet topic still gets its last messages into the file within the interval.
            self.writer.flush_if_due()
            if on_tick is not None:
                on_tick()
        # Drain: each step takes one ready message; stop at the first step that took none.
        while True:
            before = self.messages
            executor.spin_once(timeout_sec=0)
            if self.messages == before:
                break

    @property
    def messages(self) -> int:
        """Messages written so far, all topics."""
        return sum(topic.messages for topic in self.recorded.values())
