"""What every vgd_ros node shares: QoS profiles, typed parameters, once-per-cause logging, main()."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

__all__ = [
    "LATCHED_QOS",
    "RELIABLE_QOS",
    "SENSOR_QOS",
    "ParamSpec",
    "ProblemLog",
    "declare_dataclass",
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


@dataclass(frozen=True)
class ParamSpec:
    """Documentation and range of one ROS parameter (the default comes from the dataclass)."""

    description: str
    low: float | None = None
    high: float | None = None


def _descriptor(name: str, spec: ParamSpec, default: Any) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(name=name, description=spec.description)
    if spec.low is not None and spec.high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            descriptor.integer_range = [
                IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
            ]
        elif isinstance(default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
            ]
    return descriptor


def declare_dataclass(
    node: Node,
    cls: type[T],
    specs: Mapping[str, ParamSpec],
    *,
    prefix: str = "",
    defaults: Mapping[str, Any] | None = None,
) -> T:
    """Declare one ROS parameter per field of the frozen dataclass ``cls`` and build it.

    Only the fields named in ``specs`` become parameters (with their description and range);
    the others keep the dataclass default. ``None`` defaults are declared as NaN (floats), so a
    YAML file can leave them unset. Tuples are declared as arrays.
    """
    values: dict[str, Any] = {}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name, spec in specs.items():
        if name not in fields:
            raise KeyError(f"{cls.__name__} has no field {name!r}")
        field = fields[name]
        default = (defaults or {}).get(name, field.default)
        if default is dataclasses.MISSING:
            default = field.default_factory()  # type: ignore[misc]
        ros_default = float("nan") if default is None else default
        if isinstance(ros_default, tuple):
            ros_default = list(ros_default)
        value = node.declare_parameter(
            prefix + name, ros_default, _descriptor(prefix + name, spec, ros_default)
        ).value
        if default is None and isinstance(value, float) and math.isnan(value):
            value = None
        elif isinstance(default, tuple):
            value = tuple(value)
        values[name] = value
    return cls(**values)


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
