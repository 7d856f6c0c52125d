"""Replaying a bag live (``vgd play``): raw CDR, the recorded QoS, the recorded timing.

Messages are published exactly as stored (serialized CDR handed to ``Publisher.publish`` as
``bytes``, never deserialized), each at its log time relative to the start of the playback,
divided by the rate. A player that falls behind (a slow disk, a loaded machine) publishes the late
messages at once rather than dropping them, and reports how late it got.

QoS: a topic is published with the profile its bag recorded; with several recorded profiles, with
the strongest of each policy (:func:`~vgd_ros.io.qos.publisher_qos`: a publisher that serves
every subscriber the recorded ones served); with none, with :data:`~vgd_ros.io.qos.FALLBACK_QOS`
(the player says so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vgd_ros.errors import BagError, ConfigError
from vgd_ros.io.bag import BagMessage, BagReader, find_topic, message_class
from vgd_ros.io.qos import FALLBACK_QOS, publisher_qos, qos_to_rclpy

__all__ = ["BagPlayer", "PlayOptions", "PlayProgress", "PlaySummary"]

#: /clock as rosbag2 publishes it (and rclpy's time source subscribes to it).
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: After the last message, how long reliable publishers may wait for their acknowledgements,
#: so that the process ending does not cut a retransmission short. Between processes Fast DDS
#: often acknowledges only on its next heartbeat (seconds away), so the wait is kept short.
LINGER_S = 0.5


@dataclass(frozen=True)
class PlayOptions:
    """How a bag is replayed.

    Attributes:
        rate: speed factor of the playback (2 plays twice as fast); > 0.
        start_s: seconds into the bag to start at. The last message before that point of each
            latched (transient-local) topic, such as the rig calibration, is still published
            first: it is the state the rest of the bag assumes.
        loop: start over at the end, until interrupted. Each pass starts right after the last
            message of the previous one.
        topics: play only these topics (None: every topic).
        clock_hz: publish the bag time being played on ``/clock`` (``rosgraph_msgs/Clock``) at
            this rate, Hz; 0: no ``/clock``.
        wait_for: before the first message of each topic of ``wait_topics``, wait until that
            topic has at least this many matched subscriptions; 0: do not wait. The wait is per
            topic, at its first message, because a graph may subscribe in stages: the ingest
            node subscribes to the images only once it has the rig calibration, which the bag
            holds before them. The schedule resumes after the wait (nothing is published late
            because of it).
        wait_topics: the topics ``wait_for`` counts on (None: every played topic).
        wait_timeout_s: stop waiting for a topic after this many seconds and play it anyway
            (None: no limit).
    """

    rate: float = 1.0
    start_s: float = 0.0
    loop: bool = False
    topics: tuple[str, ...] | None = None
    clock_hz: float = 0.0
    wait_for: int = 0
    wait_topics: tuple[str, ...] | None = None
    wait_timeout_s: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ConfigError(f"rate must be a positive number, got {self.rate!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ConfigError(f"start must be >= 0 seconds, got {self.start_s!r}")
        if not (math.isfinite(self.clock_hz) and self.clock_hz >= 0):
            raise ConfigError(f"clock rate must be >= 0 Hz, got {self.clock_hz!r}")
        if self.wait_for < 0:
            raise ConfigError(f"wait_for must be >= 0 subscriptions, got {self.wait_for!r}")
        if self.wait_timeout_s is not None and not self.wait_timeout_s >= 0:
            raise ConfigError(f"wait timeout must be >= 0 seconds, got {self.wait_timeout_s!r}")


@dataclass(frozen=True)
class PlayProgress:
    """Where a playback is: messages of this pass, its bag seconds, the pass (0 = first).

    ``total`` is the number of messages a pass publishes, or None after a ``--start`` (the bag's
    index counts per topic, not per time; counting would read the bag twice). ``pass_done``
    marks the one report sent when a pass has published its last message.
    """

    published: int
    total: int | None
    bag_s: float
    duration_s: float
    loop: int
    pass_done: bool = False


@dataclass
class PlaySummary:
    """What a playback did: messages, passes finished, wall time, worst lateness.

    ``unmatched`` lists the wait topics whose wait timed out short of subscriptions.
    """

    messages: int = 0
    passes: int = 0
    wall_s: float = 0.0
    max_late_s: float = 0.0
    interrupted: bool = False
    unmatched: list[str] = field(default_factory=list)


class BagPlayer:
    """Publishes a bag's messages live from ``node``; see the module docstring.

    Opening reads the bag's topics and creates one publisher per played topic (plus ``/clock``).
    :attr:`notes` lists what the user should know (topics without recorded QoS, skipped topics);
    :attr:`wait_topics` are the topics whose first message waits for subscriptions.

    Raises:
        BagError: a missing or damaged bag, a requested topic the bag lacks, or a requested
            topic whose type is not installed.
    """

    def __init__(self, bag_path: str | Path, node: Node, options: PlayOptions) -> None:
        self.options = options
        self.notes: list[str] = []
        self._bag = BagReader(bag_path)
        self._bag.__enter__()
        try:
            self._setup(node)
        except BaseException:
            self.close()
            raise

    def _setup(self, node: Node) -> None:
        bag, options = self._bag, self.options
        available = bag.topics()
        if options.topics is None:
            chosen = list(available)
        else:
            chosen = []
            for wanted in options.topics:
                name = find_topic(wanted, available)
                if name is None:
                    raise BagError(f"bag {str(bag.path)!r} has no topic {wanted!r}")
                chosen.append(name)
        self.publishers: dict[str, Publisher] = {}
        self.latched: set[str] = set()
        for name in chosen:
            summary = available[name]
            try:
                cls = message_class(summary.msgtype)
            except BagError:
                if options.topics is not None:
                    raise
                self.notes.append(f"{name}: type {summary.msgtype} is not installed, not played")
                continue
            if len(summary.qos) == 1:
                qos = qos_to_rclpy(summary.qos[0])
            elif summary.qos:
                qos = publisher_qos([qos_to_rclpy(q) for q in summary.qos])
            else:
                qos = FALLBACK_QOS
                self.notes.append(
                    f"{name}: no QoS recorded, publishing reliable, transient local, keep last "
                    f"{FALLBACK_QOS.depth} (reaches every subscriber)"
                )
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                self.latched.add(name)
            self.publishers[name] = node.create_publisher(cls, name, qos)
        counts = [available[name].count for name in self.publishers]
        self.total = sum(counts) if options.start_s == 0 else None
        self._origin_ns = bag.start_ns + round(options.start_s * 1e9)
        if self._origin_ns >= bag.end_ns:
            # Nothing would be played (and --loop would republish the latched topics forever).
            raise ConfigError(
                f"--start {options.start_s:g} s is past the end of the bag "
                f"({(bag.end_ns - bag.start_ns) / 1e9:.3f} s long)"
            )
        self.duration_s = max(0.0, (bag.end_ns - 1 - self._origin_ns) / 1e9)
        self._clock = None
        if options.clock_hz > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_msg = Clock()
            self._clock = node.create_publisher(Clock, "/clock", CLOCK_QOS)
        wait_topics = options.wait_topics if options.wait_topics is not None else chosen
        self.wait_topics: tuple[str, ...] = ()
        for wanted in wait_topics:
            name = find_topic(wanted, {n: available[n] for n in self.publishers})
            if name is None:
                raise ConfigError(f"wait topic {wanted!r} is not one of the played topics")
            self.wait_topics += (name,)

    def close(self) -> None:
        """Close the bag (publishers belong to the node and go with it)."""
        self._bag.__exit__(None, None, None)

    def __enter__(self) -> BagPlayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def play(
        self,
        progress: Callable[[PlayProgress], None] | None = None,
        note: Callable[[str], None] = lambda line: None,
    ) -> PlaySummary:
        """Publish the bag (again and again with ``loop``) until its end or Ctrl-C.

        Ctrl-C (``KeyboardInterrupt``) ends the playback at once and is reported in the
        summary, not raised. After a complete playback, reliable publishers wait up to
        :data:`LINGER_S` for their subscribers' acknowledgements. ``note`` gets one line when
        a wait for subscriptions begins and when one times out.
        """
        summary = PlaySummary()
        started = time.monotonic()
        self._t0 = started
        self._waits = set(self.wait_topics) if self.options.wait_for > 0 else set()
        try:
            while True:
                self._play_pass(summary, progress, note)
                summary.passes += 1
                if not self.options.loop:
                    break
                self._t0 = time.monotonic()
            for pub in self.publishers.values():
                pub.wait_for_all_acked(Duration(seconds=LINGER_S))
        except KeyboardInterrupt:
            summary.interrupted = True
        summary.wall_s = time.monotonic() - started
        return summary

    def _latched_before_start(self) -> list[BagMessage]:
        """Each latched topic's last message before the start point, in log-time order."""
        if self.options.start_s == 0 or not self.latched:
            return []
        last: dict[str, BagMessage] = {}
        for message in self._bag.messages(sorted(self.latched)):
            if message.log_time_ns >= self._origin_ns:
                break
            last[message.topic] = message
        return sorted(last.values(), key=lambda m: m.log_time_ns)

    def _wait_for_subscriptions(
        self, topic: str, summary: PlaySummary, note: Callable[[str], None]
    ) -> None:
        """Wait for ``topic``'s subscriptions before its first message.

        The schedule then resumes where it stopped: the wait shifts every later message.
        """
        self._waits.discard(topic)
        publisher, need = self.publishers[topic], self.options.wait_for
        if publisher.get_subscription_count() >= need:
            return
        hint = "" if self.options.wait_topics else " (every played topic waits: --wait-topics)"
        note(f"waiting for {need} subscription(s) on {topic}{hint}")
        began = time.monotonic()
        timeout = self.options.wait_timeout_s
        while publisher.get_subscription_count() < need:
            if timeout is not None and time.monotonic() - began >= timeout:
                summary.unmatched.append(topic)
                note(f"{topic}: short of subscriptions after {timeout:g} s; playing it anyway")
                break
            time.sleep(0.01)
        self._t0 += time.monotonic() - began

    def _play_pass(
        self,
        summary: PlaySummary,
        progress: Callable[[PlayProgress], None] | None,
        note: Callable[[str], None],
    ) -> None:
        """One pass over the bag, its start point played at monotonic time ``self._t0``."""
        scale = 1.0 / (self.options.rate * 1e9)
        published = 0
        for message in self._latched_before_start():
            if message.topic in self._waits:
                self._wait_for_subscriptions(message.topic, summary, note)
            self.publishers[message.topic].publish(message.raw)
            published += 1
            summary.messages += 1
        self._tick_clock(self._t0, self._origin_ns)
        for message in self._bag.messages(self.publishers):
            if message.log_time_ns < self._origin_ns:
                continue
            if message.topic in self._waits:
                self._wait_for_subscriptions(message.topic, summary, note)
            due = self._t0 + (message.log_time_ns - self._origin_ns) * scale
            self._sleep_until(due, message.log_time_ns)
            self.publishers[message.topic].publish(message.raw)
            published += 1
            summary.messages += 1
            summary.max_late_s = max(summary.max_late_s, time.monotonic() - due)
            if progress is not None:
                bag_s = (message.log_time_ns - self._origin_ns) / 1e9
                progress(
                    PlayProgress(published, self.total, bag_s, self.duration_s, summary.passes)
                )
        if progress is not None:
            progress(
                PlayProgress(
                    published, self.total, self.duration_s, self.duration_s, summary.passes,
                    pass_done=True,
                )
            )  # fmt: skip

    def _sleep_until(self, due: float, due_ns: int) -> None:
        """Sleep until ``due`` (monotonic s), publishing ``/clock`` ticks on the way.

        ``due_ns`` is the log time of the message due then: the clock never shows a later time
        before that message is out, so a sim-time subscriber never receives a message from its
        past just because the player woke up late.
        """
        while True:
            now = time.monotonic()
            if self._clock is None or self._next_tick > due:
                if due > now:
                    time.sleep(due - now)
                return
            if self._next_tick > now:
                time.sleep(self._next_tick - now)
            self._tick_clock(time.monotonic(), due_ns)

    def _tick_clock(self, now: float, limit_ns: int) -> None:
        """Publish on ``/clock`` the bag time that corresponds to ``now``, at most ``limit_ns``."""
        if self._clock is None:
            return
        bag_ns = self._origin_ns + round((now - self._t0) * self.options.rate * 1e9)
        bag_ns = min(bag_ns, limit_ns)
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
        self._clock.publish(self._clock_msg)
        self._next_tick = now + 1.0 / self.options.clock_hz
