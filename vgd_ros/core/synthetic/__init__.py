"""Synthetic captures with exact ground truth: articulated scenes, a camera ring, rendering.

No ROS here (numpy, scipy only); :mod:`vgd_ros.io.synth_bag` writes a capture to a bag.
"""

from vgd_ros.core.synthetic.labels import ground_truth_labels, label_points
from vgd_ros.core.synthetic.render import (
    EPOCH_NS,
    CapturedImage,
    CaptureFrame,
    Realism,
    Renderer,
    capture,
    frame_stamp_ns,
)
from vgd_ros.core.synthetic.rig import camera_name, camera_ring, perturb_rig
from vgd_ros.core.synthetic.scenes import SCENES, Scene, build_scene
from vgd_ros.core.synthetic.shapes import (
    SHAPE_CAPSULE,
    SHAPE_SPHERE,
    SHAPE_SUPERQUADRIC,
    PartShape,
)
from vgd_ros.core.synthetic.skeleton import GroundTruthFrame, GroundTruthPart

__all__ = [
    "EPOCH_NS",
    "SCENES",
    "SHAPE_CAPSULE",
    "SHAPE_SPHERE",
    "SHAPE_SUPERQUADRIC",
    "CaptureFrame",
    "CapturedImage",
    "GroundTruthFrame",
    "GroundTruthPart",
    "PartShape",
    "Realism",
    "Renderer",
    "Scene",
    "build_scene",
    "camera_name",
    "camera_ring",
    "capture",
    "frame_stamp_ns",
    "ground_truth_labels",
    "label_points",
    "perturb_rig",
]
