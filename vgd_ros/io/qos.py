"""QoS between bags and live topics: rosbags' recorded profiles ↔ rclpy profiles.

A bag records, per topic, the QoS profiles its publishers offered (``offered_qos_profiles`` in
``metadata.yaml``). ``vgd play`` publishes with them and ``vgd record`` writes them, so a latched
topic stays latched and a sensor stream stays best-effort through a record → play cycle.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

from rclpy.duration import Duration, Infinite
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

__all__ = [
    "FALLBACK_QOS",
    "adapt_qos",
    "describe_qos",
    "publisher_qos",
    "qos_from_rclpy",
    "qos_to_rclpy",
    "settle_history",
]

#: Published when a bag recorded no QoS for a topic. Reliable + transient local is compatible
#: with every subscriber (best-effort or reliable, volatile or latched), so nothing is silently
#: lost; the price is that a late subscriber gets up to ``depth`` old messages.
FALLBACK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# rosbag2 writes an infinite duration either as rmw's int64 maximum in ns or, in older bags, as
# (INT32_MAX s, UINT32_MAX ns); both mean "no deadline / lifespan / lease".
_INFINITE_SEC = 2_147_483_647


def _duration(time: QosTime) -> Duration | None:
    if time.sec == 0 and time.nsec == 0:
        return None  # unspecified: rclpy's default
    ns = time.sec * 1_000_000_000 + time.nsec
    if time.sec >= _INFINITE_SEC or ns >= Infinite.nanoseconds:
        return Infinite
    return Duration(nanoseconds=ns)


def _time(duration: Duration) -> QosTime:
    return QosTime(
        sec=duration.nanoseconds // 1_000_000_000, nsec=duration.nanoseconds % 1_000_000_000
    )


def settle_history(profile: QoSProfile) -> QoSProfile:
    """``profile`` with a usable history: keep-last 1 if latched, else 10, where it has none.

    DDS discovery does not carry a publisher's history or depth, so a profile seen on the graph
    (and what ``ros2 bag record`` writes from it) says "unknown, depth 0", which no publisher
    accepts. The stand-ins are the ROS conventions: depth 1 for a latched topic (as tf_static:
    a late subscriber gets the latest state), the default depth 10 otherwise.
    """
    if profile.history == HistoryPolicy.KEEP_ALL or (
        profile.history == HistoryPolicy.KEEP_LAST and profile.depth >= 1
    ):
        return profile
    latched = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    settled = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=profile.reliability,
        durability=profile.durability,
        liveliness=profile.liveliness,
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )
    settled.deadline = profile.deadline
    settled.lifespan = profile.lifespan
    settled.liveliness_lease_duration = profile.liveliness_lease_duration
    return settled


def qos_to_rclpy(qos: Qos) -> QoSProfile:
    """The rclpy profile of a recorded profile (policies matched by name; history settled)."""
    kwargs = {}
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        duration = _duration(getattr(qos, name))
        if duration is not None:
            kwargs[name] = duration
    return settle_history(
        QoSProfile(
            history=HistoryPolicy[qos.history.name],
            depth=qos.depth,
            reliability=ReliabilityPolicy[qos.reliability.name],
            durability=DurabilityPolicy[qos.durability.name],
            liveliness=LivelinessPolicy.__members__.get(
                qos.liveliness.name, LivelinessPolicy.SYSTEM_DEFAULT
            ),
            avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
            **kwargs,
        )
    )


def qos_from_rclpy(profile: QoSProfile) -> Qos:
    """The recordable profile of an rclpy profile (as a publisher's endpoint info reports it)."""
    return Qos(
        history=QosHistory[profile.history.name],
        depth=profile.depth,
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=QosLiveliness[profile.liveliness.name],
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


def adapt_qos(offered: Sequence[QoSProfile], *, min_depth: int = 1) -> QoSProfile:
    """One profile that matches every offered profile, as rosbag2 chooses it.

    Reliable only if every publisher is reliable, transient local only if every publisher is
    (a stricter request would not match the others); keep-last with the largest offered depth,
    at least ``min_depth``.
    """
    return _combined(offered, all, min_depth, "adapt_qos")


def publisher_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """The profile that replays a topic recorded from several publishers: the strongest of each
    policy (reliable if any was, transient local if any was, the largest depth).

    The publisher-side counterpart of :func:`adapt_qos`: a reliable, transient-local publisher
    matches every subscriber, including the latched or reliable subscriptions that the
    recorded strongest publisher served, which a weaker one would not match.
    """
    return _combined(offered, any, 1, "publisher_qos")


def _combined(
    offered: Sequence[QoSProfile],
    every_or_any: Callable[[Iterable[bool]], bool],
    min_depth: int,
    caller: str,
) -> QoSProfile:
    """Keep-last with the largest depth (at least ``min_depth``), reliable and transient local
    when ``every_or_any`` of the (history-settled) profiles are."""
    if not offered:
        raise ValueError(f"{caller}: no offered profile")
    offered = [settle_history(p) for p in offered]
    reliable = every_or_any(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = every_or_any(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(min_depth, *(p.depth for p in offered)),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def describe_qos(qos: Qos | QoSProfile) -> str:
    """One line such as ``reliable, transient_local, keep_last 1`` (rosbags or rclpy profile)."""
    return (
        f"{qos.reliability.name.lower()}, {qos.durability.name.lower()}, "
        f"{qos.history.name.lower()} {qos.depth}"
    )
