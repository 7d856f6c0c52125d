"""The QoS a recorded topic is replayed and recorded with."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)

from vgd_ros.io.qos import adapt_qos, publisher_qos
from vgd_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS


def _profile(reliable: bool, latched: bool, depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def test_a_topic_of_several_publishers_is_replayed_with_the_strongest_policies() -> None:
    # A calibration recorded from a latched publisher and a volatile one.
    offered = [_profile(True, True, 1), _profile(False, False, 10)]
    qos = publisher_qos(offered)
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.depth == 10
    # It serves the nodes' latched and reliable subscriptions (rclpy may warn, e.g. that a volatile
    # reader misses the history); the subscriber-side choice, right for recording, serves
    # neither.
    assert qos_check_compatible(qos, LATCHED_QOS)[0] != QoSCompatibility.ERROR
    assert qos_check_compatible(qos, RELIABLE_QOS)[0] != QoSCompatibility.ERROR
    weakest = adapt_qos(offered)
    assert weakest.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos_check_compatible(weakest, LATCHED_QOS)[0] == QoSCompatibility.ERROR
    assert qos_check_compatible(weakest, RELIABLE_QOS)[0] == QoSCompatibility.ERROR


def test_a_keep_all_recording_is_replayed_keep_last_of_at_least_one() -> None:
    # A bag's metadata may hold keep-all with depth 0.
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=0)
    assert publisher_qos([keep_all, keep_all]).depth >= 1
