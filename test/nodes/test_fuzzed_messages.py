"""No message ends a node: each subscribed message type, valid but for one field that hypothesis
breaks, through the callback the executor calls. Every bad field must be refused by a check that
names it (the guard catching an unforeseen exception counts as a failure here), and the node
must still answer a good message afterwards."""

from __future__ import annotations

import contextlib
import itertools

import numpy as np
import pytest
from camera_inputs import SECOND, Recorder, calibration, mask_image, small_rig
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from message_fuzz import mutate, mutations, subscription_callback, unforeseen_failures
from rclpy.parameter import Parameter

pytestmark = pytest.mark.ros

FRAME = SECOND // 10
FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
GRID = {"grid_min": [-1.0, -1.0, 0.0], "grid_max": [1.0, 1.0, 2.0], "resolution": 0.25}


@pytest.fixture
def nodes(ros_context):
    """``with nodes(cls, **params) as node``: a fresh node of ``cls`` for one hypothesis example
    (so that a failing example fails alone), its publishers recorders."""

    @contextlib.contextmanager
    def make(cls, **params):
        overrides = [Parameter(n, value=v) for n, v in params.items()]
        node = cls(context=ros_context, parameter_overrides=overrides)
        for name, value in list(vars(node).items()):
            if (name.endswith("pub") or name == "publisher") and value is not None:
                setattr(node, name, Recorder(value.msg_type))
        try:
            yield node
        finally:
            node.destroy_node()

    return make


def published(node) -> int:
    return sum(len(v.messages) for v in vars(node).values() if isinstance(v, Recorder))


def two_balls_grid(stamp_ns: int):
    from vgd_ros.conversions.grid import occupancy_to_msg
    from vgd_ros.core.types import GridGeometry, OccupancyGrid

    idx = np.indices((24, 12, 12)).reshape(3, -1).T
    mask = (np.linalg.norm(idx - (6, 6, 6), axis=1) <= 4.5) | (
        np.linalg.norm(idx - (15, 6, 6), axis=1) <= 4.5
    )
    geometry = GridGeometry(origin=np.zeros(3), resolution=0.02, shape=(24, 12, 12))
    probability = mask.reshape(24, 12, 12).astype(np.float32)
    return occupancy_to_msg(OccupancyGrid(stamp_ns, geometry, probability, 0.5), frame_id="world")


def decomposition_msgs(stamp_ns: int):
    from vgd_ros.conversions.grid import labelled_voxels_to_cloud, occupancy_from_msg
    from vgd_ros.conversions.parts import ellipsoids_to_msg
    from vgd_ros.core.decomposition.labels import ellipsoid_voxels
    from vgd_ros.core.decomposition.vgd import decompose

    grid = occupancy_from_msg(two_balls_grid(stamp_ns))
    result = decompose(grid)
    voxels = ellipsoid_voxels(result, grid)
    return {
        "ellipsoids": ellipsoids_to_msg(result, frame_id="world"),
        "labelled_voxels": labelled_voxels_to_cloud(voxels, frame_id="world", field="ellipsoid"),
    }


def silhouettes(stamp_ns: int):
    from vgd_msgs.msg import MultiViewSilhouettes

    msg = MultiViewSilhouettes()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, SECOND)
    msg.header.frame_id = "world"
    msg.camera_names = ["cam00", "cam01", "cam02"]
    msg.silhouettes = [mask_image(stamp_ns) for _ in msg.camera_names]
    return msg


def check_survives(node, send, good) -> None:
    """``send`` a good message after the fuzzed ones: the node must answer it."""
    before = published(node)
    send(good)
    assert published(node) > before, "the node answers no good message after the fuzzed ones"
    assert unforeseen_failures(node) == {}


STAMPS = itertools.count(1)


def next_stamp() -> int:
    return 1_700_000_000 * SECOND + next(STAMPS) * FRAME


@pytest.mark.parametrize("node_name", ["camera_ingest", "occupancy_fusion"])
@FUZZ
@given(data=mutations(calibration(small_rig())))
def test_fuzzed_rig_calibration(nodes, node_name, data) -> None:
    from vgd_ros.nodes.camera_ingest import CameraIngestNode
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    cls, params = {
        "camera_ingest": (CameraIngestNode, {}),
        "occupancy_fusion": (OccupancyFusionNode, GRID),
    }[node_name]
    with nodes(cls, **params) as node:
        on_calibration = subscription_callback(node, "rig_calibration")
        on_calibration(mutate(calibration(small_rig()), data))
        assert unforeseen_failures(node) == {}
        on_calibration(calibration(small_rig()))
        assert (node.stage if node_name == "camera_ingest" else node.fusion) is not None


@FUZZ
@given(data=mutations(mask_image(0)))
def test_fuzzed_image(nodes, data) -> None:
    from vgd_ros.nodes.camera_ingest import CameraIngestNode

    with nodes(CameraIngestNode) as node:
        subscription_callback(node, "rig_calibration")(calibration(small_rig()))
        names = ("cam00", "cam01", "cam02")
        on = {n: subscription_callback(node, f"{n}/image_raw") for n in names}
        on["cam00"](mutate(mask_image(next_stamp()), data))
        assert unforeseen_failures(node) == {}

        def good_sets(_) -> None:
            # Two instants: the synchronizer emits a set once a later one shows it complete.
            for stamp in (next_stamp(), next_stamp(), next_stamp()):
                for callback in on.values():
                    callback(mask_image(stamp))

        check_survives(node, good_sets, None)


@FUZZ
@given(data=mutations(silhouettes(0)))
def test_fuzzed_silhouettes(nodes, data) -> None:
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    with nodes(OccupancyFusionNode, **GRID) as node:
        subscription_callback(node, "rig_calibration")(calibration(small_rig()))
        on_set = subscription_callback(node, "silhouettes")
        on_set(mutate(silhouettes(next_stamp()), data))
        assert unforeseen_failures(node) == {}
        check_survives(node, on_set, silhouettes(next_stamp()))


@FUZZ
@given(data=mutations(two_balls_grid(0)))
def test_fuzzed_occupancy(nodes, data) -> None:
    from vgd_ros.nodes.decomposition import DecompositionNode

    with nodes(DecompositionNode) as node:
        on_grid = subscription_callback(node, "occupancy")
        on_grid(mutate(two_balls_grid(next_stamp()), data))
        assert unforeseen_failures(node) == {}
        check_survives(node, on_grid, two_balls_grid(next_stamp()))


@pytest.mark.parametrize("topic", ["ellipsoids", "labelled_voxels"])
@FUZZ
@given(data=st.data())
def test_fuzzed_decomposition_outputs(nodes, topic, data) -> None:
    from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode

    with nodes(LooseLimbedModelNode) as node:
        topics = ("ellipsoids", "labelled_voxels")
        on = {t: subscription_callback(node, t) for t in topics}
        msgs = decomposition_msgs(next_stamp())
        mutate(msgs[topic], data.draw(mutations(msgs[topic]), label="mutation"))
        for t, msg in msgs.items():
            on[t](msg)
        assert unforeseen_failures(node) == {}

        def good_frame(_) -> None:
            for t, msg in decomposition_msgs(next_stamp()).items():
                on[t](msg)

        check_survives(node, good_frame, None)
