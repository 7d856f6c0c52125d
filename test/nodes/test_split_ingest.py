"""Scale-out: two camera_ingest instances of 8 cameras each feeding one occupancy_fusion give the
same grids, bit for bit, as one camera_ingest serving all 16 cameras (the dog_man scene).

The nodes' callbacks are called with the bag's messages and each other's outputs (what DDS
hands over between hosts, unchanged); the topics and parameters are those a split deployment
uses (docs/live.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import Recorder
from rclpy.parameter import Parameter
from vgd_msgs.msg import MultiViewSilhouettes, OccupancyGrid3D

from vgd_ros.io.bag import BagReader
from vgd_ros.io.synth_bag import write_scene_bag

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def dog_man_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("split") / "dog_man"
    write_scene_bag("dog_man", path, cameras=16, frames=3, size=(64, 48), background_frames=2)
    return path


def _ingest(context, name: str, cameras: list[str] | None):
    from vgd_ros.nodes.camera_ingest import CameraIngestNode

    params = [Parameter("ingest.cameras", value=cameras)] if cameras else []
    node = CameraIngestNode(
        context=context, cli_args=["--ros-args", "-r", f"__node:={name}"],
        parameter_overrides=params,
    )  # fmt: skip
    node.publisher = Recorder(MultiViewSilhouettes)
    return node


def _fusion(context, name: str, inputs: list[str]):
    from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

    node = OccupancyFusionNode(
        context=context, cli_args=["--ros-args", "-r", f"__node:={name}"],
        parameter_overrides=[Parameter("inputs", value=inputs)],
    )  # fmt: skip
    node.grid_pub, node.cloud_pub = Recorder(OccupancyGrid3D), Recorder()
    return node


def _grids(fusion) -> dict[int, np.ndarray]:
    return {
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: np.frombuffer(
            m.probability, np.float32
        )
        for m in fusion.grid_pub.messages
    }


def test_two_ingest_instances_give_the_grids_of_one(ros_context, dog_man_bag):
    cameras = [f"cam{i:02d}" for i in range(16)]
    one = _ingest(ros_context, "camera_ingest", None)
    halves = {
        "silhouettes_a": _ingest(ros_context, "camera_ingest_a", cameras[:8]),
        "silhouettes_b": _ingest(ros_context, "camera_ingest_b", cameras[8:]),
    }
    fusion_one = _fusion(ros_context, "occupancy_fusion", ["silhouettes"])
    fusion_split = _fusion(ros_context, "occupancy_fusion_split", list(halves))
    nodes = [one, *halves.values(), fusion_one, fusion_split]
    forwarded = dict.fromkeys(["silhouettes", *halves], 0)

    def forward() -> None:
        """Hand each ingest's new sets to its fusion, as the silhouette topics would."""
        for topic, ingest, fusion in (
            ("silhouettes", one, fusion_one),
            *((topic, ingest, fusion_split) for topic, ingest in halves.items()),
        ):
            for msg in ingest.publisher.messages[forwarded[topic] :]:
                fusion._on_silhouettes(topic, msg)
            forwarded[topic] = len(ingest.publisher.messages)

    try:
        with BagReader(dog_man_bag) as bag:
            calibration = next(msg for _, msg in bag.read(["rig_calibration"]))
            for node in nodes:
                node._on_calibration(calibration)
            for message, image in bag.read([f"{c}/image_raw" for c in cameras]):
                camera = message.topic.split("/")[0]
                one._on_image(camera, image)
                halves["silhouettes_a" if camera in cameras[:8] else "silhouettes_b"]._on_image(
                    camera, image
                )
                forward()
        for ingest in (one, *halves.values()):  # the end of the input: the idle flush
            ingest._publish(ingest.stage, ingest.stage.flush())
        forward()
        assert all(len(h.stage.names) == 8 for h in halves.values())
        single, split = _grids(fusion_one), _grids(fusion_split)
        assert len(single) == 3  # every frame with the objects in view
        assert sorted(split) == sorted(single)
        for stamp, grid in single.items():
            assert grid.max() > 0.5  # something is occupied
            np.testing.assert_array_equal(split[stamp], grid)
        assert fusion_split.problems.counts == {}
    finally:
        for node in nodes:
            node.destroy_node()
