"""Ground-truth messages: what a producer may leave out, and what it may round."""

from __future__ import annotations

import numpy as np
import pytest

from vgd_ros.conversions.ground_truth import ground_truth_from_msg, ground_truth_to_msg
from vgd_ros.core.synthetic.scenes import build_scene

pytestmark = pytest.mark.ros


def test_unused_shape_fields_and_a_rounded_quaternion_are_taken() -> None:
    frame = build_scene("balls").ground_truth(0.0, stamp_ns=1)
    msg = ground_truth_to_msg(frame)
    ball = msg.parts[0]
    radius = ball.radii.x
    # A sphere needs only radii.x and no exponents (GroundTruthPart.msg).
    ball.radii.y = ball.radii.z = 0.0
    ball.exponent_axial = ball.exponent_section = 0.0
    # An identity turned 90° about z, typed with 4 decimals (norm 0.99999).
    o = ball.pose.orientation
    o.x, o.y, o.z, o.w = 0.0, 0.0, 0.7071, 0.7071
    part = ground_truth_from_msg(msg).parts[0]
    np.testing.assert_allclose(part.shape.radii, [radius] * 3)
    assert np.linalg.det(part.rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(part.rotation @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-12)
    # What it wrote itself comes back as it was.
    again = ground_truth_from_msg(ground_truth_to_msg(frame)).parts[0]
    np.testing.assert_allclose(again.shape.radii, frame.parts[0].shape.radii)
