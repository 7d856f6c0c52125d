"""The loose_limbed_model node publishes each confirmed part's pose on /tf as ``part_<id>``."""

from __future__ import annotations

import pytest
from camera_inputs import Recorder
from test_loose_limbed_model_node import FRAME, frame_msgs

pytestmark = pytest.mark.ros


def test_confirmed_parts_go_out_on_tf_with_the_model(ros_context) -> None:
    from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode

    node = LooseLimbedModelNode(context=ros_context)
    try:
        node.model_pub, node.marker_pub, node.tf_pub = Recorder(), Recorder(), Recorder()
        node.voxel_pub = Recorder()
        for t in range(6):
            ellipsoids, _, voxels = frame_msgs((t + 1) * FRAME, t)
            node._on_voxels(voxels)
            node._on_ellipsoids(ellipsoids)
        assert len(node.tf_pub.messages) == len(node.model_pub.messages) == 6
        # Tentative parts get no frame: the first frame's parts are all tentative.
        assert node.tf_pub.messages[0].transforms == []
        model, tf = node.model_pub.messages[-1], node.tf_pub.messages[-1]
        confirmed = [p for p in model.parts if not p.tentative]
        assert confirmed
        assert [x.child_frame_id for x in tf.transforms] == [f"part_{p.id}" for p in confirmed]
        for x, part in zip(tf.transforms, confirmed):
            assert x.header.frame_id == model.header.frame_id == "world"
            assert x.header.stamp == model.header.stamp
            assert x.transform.translation.x == pytest.approx(part.pose.pose.position.x)
            assert x.transform.rotation.w == pytest.approx(part.pose.pose.orientation.w)
    finally:
        node.destroy_node()
