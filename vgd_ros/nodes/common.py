"""What every vgd_ros node shares: QoS, typed parameters, once-per-cause logging, main()."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from vgd_ros.config import build_settings, flatten_fields
from vgd_ros.core.stamps import StampOrder, StampVerdict

__all__ = [
    "LATCHED_QOS",
    "RELIABLE_QOS",
    "SENSOR_QOS",
    "ProblemLog",
    "check_stamp",
    "declare_settings",
    "run_node",
]

#: Images and other high-rate streams: keep-last 5, best effort, volatile.
SENSOR_QOS = qos_profile_sensor_data
#: Calibration and the latest model: late subscribers get the last message (as tf_static).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Results: reliable, volatile, a few frames of slack.
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

T = TypeVar("T")


def declare_settings(node: Node, cls: type[T]) -> T:
    """Declare one read-only ROS parameter per leaf field of the settings dataclass ``cls``.

    Names, defaults and descriptions come from :func:`vgd_ros.config.flatten_fields`, so a node
    and ``vgd run`` read a params file the same way. Values a params file sets are validated by
    the dataclass; a bad one raises :class:`~vgd_ros.errors.ConfigError` naming it.
    """
    values: dict[str, Any] = {}
    for name, default, doc in flatten_fields(cls):
        descriptor = ParameterDescriptor(name=name, description=doc, read_only=True)
        if isinstance(default, tuple) and not default:
            # An empty list has no ROS type: declare the type, unset means "the default".
            value = node.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor).value
        else:
            ros_default = list(default) if isinstance(default, tuple) else default
            value = node.declare_parameter(name, ros_default, descriptor).value
        if value is not None:
            values[name] = value
    return build_settings(cls, values, node=node.get_name())


class ProblemLog:
    """Logs each cause of trouble once (then only counts it), so bad input never floods the log.

    A cause is a short key such as ``"encoding:cam03"``; :meth:`report` logs the first occurrence
    of a key at warning level and counts every occurrence.
    """

    def __init__(self, node: Node) -> None:
        self._logger = node.get_logger()
        self.counts: dict[str, int] = {}

    def report(self, cause: str, message: str) -> None:
        count = self.counts.get(cause, 0) + 1
        self.counts[cause] = count
        if count == 1:
            self._logger.warning(f"{message} (logged once; further cases are counted)")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def check_stamp(
    node: Node,
    stamps: StampOrder,
    problems: ProblemLog,
    stream: str,
    stamp_ns: int,
    *,
    label: str,
    what: str,
) -> StampVerdict:
    """Classify ``stamp_ns`` of ``stream`` and say so: a restart is logged (the caller resets its
    state), a stale stamp is reported once per stream (the caller drops the message).

    ``label`` names the source in the log (a topic), ``what`` the message kind ("image").
    """
    newest, last = stamps.newest_ns, stamps.last_ns(stream)
    verdict = stamps.classify(stream, stamp_ns)
    if verdict is StampVerdict.RESTART:
        node.get_logger().info(
            f"{label}: header.stamp {stamp_ns} ns is before the newest {newest} ns "
            "(the source restarted): state reset"
        )
    elif verdict is StampVerdict.STALE:
        problems.report(
            f"stamp:{stream}",
            f"{label}: header.stamp {stamp_ns} ns is not later than the previous {what}'s "
            f"{last} ns (duplicate or out of order): {what} dropped",
        )
    return verdict


def run_node(factory: Callable[..., Node], args: Sequence[str] | None = None) -> int:
    """``main()`` of a node executable: init, spin until Ctrl-C, clean shutdown."""
    rclpy.init(args=list(sys.argv if args is None else args))
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    except rclpy.executors.ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
