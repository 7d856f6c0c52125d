"""A node's live counters: published on ``/diagnostics`` once a second, summed up at the end, and
a warning, once per episode, when the node falls behind.

Each node counts its inputs and outputs by name (a camera, a topic), the messages lost on the
way (gaps in a publisher's sequence numbers: a best-effort queue that overflowed), what its
stage dropped (images no set could take, partial sets), and the time of each stage of its
callbacks. Once a second it publishes one ``diagnostic_msgs/DiagnosticStatus`` named after the
node on ``/diagnostics`` (the absolute topic every ROS diagnostics tool reads, also in a
namespace), with these keys (``vgd top`` shows them):

* ``in <name> Hz`` / ``out <name> Hz``: messages per second over the last period;
* ``in <name>`` / ``out <name>`` / ``lost <name>``: totals since the start;
* what the node's stage counts itself (``dropped <camera>``, ``partial sets``, ``queue <name>``:
  messages waiting now, ...);
* ``ms <stage>``: mean milliseconds per call over the last period; ``busy``: the fraction of
  the period spent in the stages.

A node falls behind when its stages kept it busy for more than ``BEHIND_BUSY`` of a period or
when messages were lost on the way to it; the first such period of an episode logs a warning
naming the stage that took the most time, the status turns WARN, and the next period without
either ends the episode (an info line says so).
"""

from __future__ import annotations

import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.subscription import MessageInfo

from vgd_ros.nodes.common import RELIABLE_QOS

__all__ = ["BEHIND_BUSY", "DIAGNOSTICS_TOPIC", "NodeDiagnostics"]

#: The ROS convention: one absolute topic for every node's diagnostics.
DIAGNOSTICS_TOPIC = "/diagnostics"
#: Busy more than this fraction of a period means the node cannot keep up with its input.
BEHIND_BUSY = 0.9


class NodeDiagnostics:
    """Counters of one node and their ``/diagnostics`` publisher.

    Args:
        node: the node; its name names the status.
        period_s: seconds between two statuses (steady clock, also under sim time).
    """

    def __init__(self, node: Node, *, period_s: float = 1.0) -> None:
        self._node = node
        self.period_s = period_s
        self.inputs: Counter[str] = Counter()
        self.outputs: Counter[str] = Counter()
        #: Messages lost on the way, per input (sequence-number gaps).
        self.lost: Counter[str] = Counter()
        #: Seconds spent in each stage since the start, and calls.
        self.stage_s: defaultdict[str, float] = defaultdict(float)
        self.stage_calls: Counter[str] = Counter()
        self._watched: list[Callable[[], Mapping[str, int]]] = []
        self._last_sequence: dict[tuple[str, bytes], int] = {}
        self._previous = self._snapshot()
        self._previous_t = time.monotonic()
        #: Periods that started an episode of falling behind (each logged one warning).
        self.behind_episodes = 0
        self._behind = False
        self.started = time.monotonic()
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, RELIABLE_QOS)
        node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def watch(self, values: Callable[[], Mapping[str, int]]) -> None:
        """Report ``values()`` (key → count, as the stage keeps them) in every status."""
        self._watched.append(values)

    def ready(self, warm_up_s: float | None = None) -> None:
        """Log the node's one "ready" line (after its warm-up, once it subscribed)."""
        kernels = "" if warm_up_s is None else f", kernels warmed up in {warm_up_s:.1f} s"
        self._node.get_logger().info(
            f"ready{kernels}; counters on {DIAGNOSTICS_TOPIC} every {self.period_s:g} s"
        )

    def received(self, name: str, info: MessageInfo | None = None) -> None:
        """Count one input message; with its ``MessageInfo``, count the ones lost before it."""
        self.inputs[name] += 1
        if info is None or info.get("publication_sequence_number") is None:
            return
        gid = info.get("publisher_gid") or {}
        key = (name, bytes(gid.get("data", b"")))
        sequence = info["publication_sequence_number"]
        last = self._last_sequence.get(key)
        self._last_sequence[key] = sequence
        if last is not None and sequence > last + 1:
            self.lost[name] += sequence - last - 1

    def sent(self, name: str, count: int = 1) -> None:
        self.outputs[name] += count

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the enclosed work as stage ``name``."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.stage_s[name] += time.perf_counter() - start
            self.stage_calls[name] += 1

    def _snapshot(self) -> dict[str, Counter]:
        return {
            "in": Counter(self.inputs),
            "out": Counter(self.outputs),
            "lost": Counter(self.lost),
            "s": Counter(self.stage_s),
            "calls": Counter(self.stage_calls),
        }

    def publish(self) -> DiagnosticStatus:
        """Publish the status of the period that just ended (the timer calls this)."""
        now = time.monotonic()
        elapsed = max(now - self._previous_t, 1e-9)
        current = self._snapshot()
        delta = {key: current[key] - self._previous[key] for key in current}
        self._previous, self._previous_t = current, now
        busy = sum(delta["s"].values()) / elapsed
        lost = sum(delta["lost"].values())
        status = DiagnosticStatus(
            name=self._node.get_fully_qualified_name(),
            hardware_id=self._node.get_name(),
            level=DiagnosticStatus.OK,
            message="ok",
        )
        behind = busy > BEHIND_BUSY or lost > 0
        if behind:
            slowest = max(delta["s"], key=delta["s"].get, default="callbacks")
            status.level = DiagnosticStatus.WARN
            status.message = (
                f"falling behind: busy {busy:.0%} of the time, stage {slowest!r} the slowest, "
                f"{lost} message(s) lost on the way"
            )
            if not self._behind:
                self.behind_episodes += 1
                self._node.get_logger().warning(
                    f"{status.message} (warned once until it catches up; /diagnostics has "
                    "the counters)"
                )
        elif self._behind:
            self._node.get_logger().info("caught up: no longer falling behind")
        self._behind = behind
        values = [(f"in {k} Hz", f"{v / elapsed:.1f}") for k, v in sorted(delta["in"].items())]
        values += [(f"out {k} Hz", f"{v / elapsed:.1f}") for k, v in sorted(delta["out"].items())]
        values += [(f"ms {k}", f"{1000 * s / delta['calls'][k]:.2f}")
                   for k, s in sorted(delta["s"].items()) if delta["calls"][k]]  # fmt: skip
        values.append(("busy", f"{busy:.2f}"))
        values += [(k, str(v)) for k, v in self.totals().items()]
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(array)
        return status

    def totals(self) -> dict[str, int]:
        """Counts since the start and what the stage reports now, by key as in the status."""
        out: dict[str, int] = {}
        for prefix, counter in (("in", self.inputs), ("out", self.outputs), ("lost", self.lost)):
            out.update({f"{prefix} {k}": v for k, v in sorted(counter.items())})
        for values in self._watched:
            out.update(values())
        return out

    def summary(self) -> str:
        """One line of the counters since the start, for the end of a run."""
        elapsed = max(time.monotonic() - self.started, 1e-9)
        parts = [f"{k} {v}" for k, v in self.totals().items() if not k.startswith("queue")]
        parts += [
            f"ms {k} {1000 * s / self.stage_calls[k]:.1f}"
            for k, s in sorted(self.stage_s.items()) if self.stage_calls[k]
        ]  # fmt: skip
        parts.append(f"busy {sum(self.stage_s.values()) / elapsed:.0%}")
        parts.append(f"behind {self.behind_episodes} time(s)")
        return f"{self._node.get_name()}: " + ", ".join(parts)
