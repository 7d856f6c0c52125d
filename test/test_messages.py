"""Every vgd_msgs type through real DDS, MCAP bags and both CDR serializers."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from conftest import next_domain_id
from msg_samples import VGD_TYPES, assert_same_fields, message_type, sample

from vgd_ros.io.bag import QOS_LATCHED, QOS_RELIABLE, BagReader, BagWriter
from vgd_ros.io.typestore import vgd_typestore

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("type_name", VGD_TYPES)
def test_publish_and_receive_in_one_process(ros_context, spin_until, type_name):
    import rclpy

    cls = message_type(f"vgd_msgs/{type_name}")
    expected = sample(f"vgd_msgs/{type_name}")
    pub_node = rclpy.create_node("sample_publisher", context=ros_context)
    sub_node = rclpy.create_node("sample_subscriber", context=ros_context)
    received = []
    sub_node.create_subscription(cls, "sample", received.append, 10)
    publisher = pub_node.create_publisher(cls, "sample", 10)
    assert spin_until([pub_node, sub_node], lambda: publisher.get_subscription_count() == 1)
    publisher.publish(expected)
    assert spin_until([pub_node, sub_node], lambda: bool(received))
    assert_same_fields(expected, received[0])


def test_publish_and_receive_across_processes(ros_context, spin_until):
    """A second interpreter publishes every type; this one receives and compares them."""
    import rclpy

    domain = next_domain_id()
    publisher_script = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(REPO / "test")!r})
        import rclpy
        from rclpy.context import Context
        from msg_samples import VGD_TYPES, message_type, sample
        context = Context()
        rclpy.init(context=context, domain_id={domain})
        node = rclpy.create_node("remote_publisher", context=context)
        pubs = [(node.create_publisher(message_type("vgd_msgs/" + t), "remote/" + t, 10),
                 sample("vgd_msgs/" + t)) for t in VGD_TYPES]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            for pub, msg in pubs:
                if pub.get_subscription_count():
                    pub.publish(msg)
            time.sleep(0.1)
        """
    )
    # The subscriber joins the publisher's domain: a context of its own on that id.
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    remote = subprocess.Popen([sys.executable, "-c", publisher_script])
    try:
        node = rclpy.create_node("local_subscriber", context=context)
        received: dict[str, object] = {}
        for t in VGD_TYPES:
            node.create_subscription(
                message_type(f"vgd_msgs/{t}"),
                f"remote/{t}",
                lambda msg, t=t: received.setdefault(t, msg),
                10,
            )
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        import time

        deadline = time.monotonic() + 30
        while len(received) < len(VGD_TYPES) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        assert sorted(received) == sorted(VGD_TYPES)
        for t in VGD_TYPES:
            assert_same_fields(sample(f"vgd_msgs/{t}"), received[t], t)
    finally:
        remote.kill()
        remote.wait()
        context.try_shutdown()


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "samples"
    with BagWriter(path) as bag:
        for i, t in enumerate(VGD_TYPES):
            qos = QOS_LATCHED if t == "RigCalibration" else QOS_RELIABLE
            bag.add_topic(f"/sample/{t}", f"vgd_msgs/msg/{t}", qos)
            bag.write(f"/sample/{t}", 1_000 + i, sample(f"vgd_msgs/{t}"))
    return path


def test_bag_layout_is_rosbag2_version_9_with_qos(sample_bag):
    document = yaml.safe_load((sample_bag / "metadata.yaml").read_text())
    info = document["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert sorted(topics) == sorted(f"/sample/{t}" for t in VGD_TYPES)
    latched = topics["/sample/RigCalibration"]["topic_metadata"]["offered_qos_profiles"]
    assert latched[0]["durability"] == "transient_local"
    assert latched[0]["reliability"] == "reliable"
    assert all(t["message_count"] == 1 for t in topics.values())


def test_bag_round_trip_with_rclpy_types(sample_bag):
    with BagReader(sample_bag) as bag:
        got = {m.topic: msg for m, msg in bag.read()}
    for t in VGD_TYPES:
        assert_same_fields(sample(f"vgd_msgs/{t}"), got[f"/sample/{t}"], t)


def test_bag_round_trip_with_rosbags_anyreader(sample_bag):
    from rosbags.highlevel import AnyReader

    # No default typestore: the definitions embedded in the bag must be enough.
    with AnyReader([sample_bag]) as reader:
        got = {c.topic: reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()}
    for t in VGD_TYPES:
        assert_same_fields(sample(f"vgd_msgs/{t}"), got[f"/sample/{t}"], t)


def test_bag_round_trip_with_mcap_library(sample_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = sample_bag.glob("*.mcap")
    got = {}
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg"
            got[channel.topic] = decoded
    for t in VGD_TYPES:
        assert_same_fields(sample(f"vgd_msgs/{t}"), got[f"/sample/{t}"], t)


@pytest.mark.parametrize("type_name", VGD_TYPES)
def test_rclpy_cdr_equals_rosbags_cdr(type_name):
    from rclpy.serialization import serialize_message

    store = vgd_typestore()
    msg = sample(f"vgd_msgs/{type_name}")
    rclpy_bytes = serialize_message(msg)
    decoded = store.deserialize_cdr(rclpy_bytes, f"vgd_msgs/msg/{type_name}")
    assert_same_fields(msg, decoded, type_name)
    rosbags_bytes = bytes(store.serialize_cdr(decoded, f"vgd_msgs/msg/{type_name}"))
    assert len(rosbags_bytes) == len(rclpy_bytes)
    # rclpy leaves CDR alignment padding uninitialized where rosbags writes zeros: every byte
    # must agree except such padding, which is less than 8 bytes before an aligned field.
    differ = [i for i, (a, b) in enumerate(zip(rosbags_bytes, rclpy_bytes)) if a != b]
    assert all(rosbags_bytes[i] == 0 for i in differ), differ
    again = store.deserialize_cdr(rosbags_bytes, f"vgd_msgs/msg/{type_name}")
    assert_same_fields(msg, again, type_name)


# The foreign types the runner, the importer and the synthetic capture write besides vgd_msgs.
WRITTEN_TYPES = (
    *(f"vgd_msgs/msg/{t}" for t in VGD_TYPES),
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/PointCloud2",
    "visualization_msgs/msg/MarkerArray",
    "tf2_msgs/msg/TFMessage",
)


@pytest.mark.parametrize("msgtype", WRITTEN_TYPES)
def test_bag_writer_bytes_are_rclpy_cdr_with_zeroed_padding(tmp_path, msgtype):
    from rclpy.serialization import serialize_message

    store = vgd_typestore()
    msg = sample(msgtype.replace("/msg/", "/"))
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic("t", msgtype)
        bag.write("t", 1, msg)
    with BagReader(tmp_path / "bag") as bag:
        (written,) = [bytes(m.raw) for m in bag.messages(["t"])]
    rclpy_bytes = serialize_message(msg)
    canonical = bytes(store.serialize_cdr(store.deserialize_cdr(rclpy_bytes, msgtype), msgtype))
    assert written == canonical
    assert len(written) == len(rclpy_bytes)


def test_core_imports_without_rclpy():
    script = textwrap.dedent(
        """
        import importlib, pkgutil, sys
        import vgd_ros.core as core
        for info in pkgutil.walk_packages(core.__path__, "vgd_ros.core."):
            importlib.import_module(info.name)
        leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("rclpy", "rosbags"))
        assert not leaked, leaked
        print("ok")
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO, check=False
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


def test_make_setup_twice_reinstalls_nothing():
    # The suite runs after `make setup`, so a further run must find every stamp up to date.
    result = subprocess.run(
        ["make", "--no-print-directory", "setup"], capture_output=True, text=True, cwd=REPO,
        check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "Nothing to be done" in result.stdout, result.stdout
    assert "pip install" not in result.stdout
    assert "cmake" not in result.stdout
