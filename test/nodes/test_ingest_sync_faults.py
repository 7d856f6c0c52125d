"""camera_ingest when cameras miss, delay or mis-stamp images: partial sets down to min_cameras,
the camera at fault named, a skewed camera left out, a loop of any length a restart at once.

The node's image callback gets constructed messages; its publisher is a recorder.
"""

from __future__ import annotations

import numpy as np
import pytest
from camera_inputs import (
    SECOND,
    calibration,
    mask_image,
    recorded_ingest_node,
    small_rig,
    warnings_about,
)

pytestmark = pytest.mark.ros

FRAME = SECOND // 10  # 10 frames/s
FOUR = ("cam00", "cam01", "cam02", "cam03")


@pytest.fixture
def make_node(ros_context):
    nodes = []

    def make(**overrides):
        node = recorded_ingest_node(ros_context, **overrides)
        node._on_calibration(calibration(small_rig(4)))
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def jitter_ns(rng: np.random.Generator) -> int:
    return int(rng.integers(-3_000_000, 3_000_000))  # ±3 ms


def published(node) -> list[tuple[int, tuple[str, ...]]]:
    """(instant, cameras) of every set published; the instant is the nearest frame number."""
    return [
        (
            round((m.header.stamp.sec * SECOND + m.header.stamp.nanosec) / FRAME),
            tuple(m.camera_names),
        )
        for m in node.publisher.messages
    ]


def test_a_camera_losing_a_quarter_of_its_images_costs_no_instant_and_is_named(
    make_node, capfd
) -> None:
    node = make_node()
    rng = np.random.default_rng(5)
    lost = set(rng.choice(np.arange(302, 340), size=10, replace=False).tolist())
    for i in range(300, 340):
        for name in FOUR:
            if not (name == "cam02" and i in lost):
                node._on_image(name, mask_image(i * FRAME + jitter_ns(rng)))
    node._publish(node.stage, node.stage.flush())
    node._check_health()
    got = published(node)
    assert [k for k, _ in got] == list(range(300, 340))
    for k, cameras in got:
        assert cameras == (tuple(n for n in FOUR if n != "cam02") if k in lost else FOUR)
    counters = node._sync_counters()
    assert counters["partial sets"] == counters["left out cam02"] == len(lost)
    assert all(counters[f"dropped {n}"] == 0 for n in FOUR)
    # The warning names the camera that drops, and no good camera is blamed.
    assert set(node.problems.counts) == {"dropping:cam02"}
    (line,) = warnings_about(capfd.readouterr().err, "drops frames")
    assert "camera 'cam02' drops frames: 30 images on cam02/image_raw" in line
    assert f"{len(lost)} sets formed without it" in line


def test_an_instant_with_fewer_than_min_cameras_gives_no_set(make_node) -> None:
    node = make_node()  # min_cameras 0.75: 3 of 4
    for i in range(300, 310):
        missing = {305: ("cam01", "cam03"), 307: ("cam00",)}.get(i, ())
        for name in FOUR:
            if name not in missing:
                node._on_image(name, mask_image(i * FRAME))
    got = published(node)
    assert [k for k, _ in got] == [k for k in range(300, 310) if k != 305]
    assert dict(got)[307] == ("cam01", "cam02", "cam03")


def test_a_set_count_given_as_min_cameras_is_used(make_node) -> None:
    node = make_node(**{"ingest.min_cameras": 2.0})
    for i in range(300, 306):
        for name in FOUR if i != 303 else ("cam00", "cam02"):
            node._on_image(name, mask_image(i * FRAME))
    assert dict(published(node))[303] == ("cam00", "cam02")


def test_a_camera_whose_clock_steps_2_s_back_is_left_out_not_a_reset(make_node, capfd) -> None:
    node = make_node()
    for i in range(300, 340):
        for name in FOUR:
            behind = 20 if name == "cam03" and i >= 310 else 0
            node._on_image(name, mask_image((i - behind) * FRAME))
    assert node.resets == 0
    got = published(node)
    assert [k for k, _ in got] == list(range(300, 340))  # no instant lost for the others
    assert all(cameras == FOUR[:3] for k, cameras in got if k >= 310)
    assert {c for c in node.problems.counts if not c.endswith("cam03")} == set()
    assert node.problems.counts["stamp-stepped:cam03"] == 1
    (line,) = warnings_about(capfd.readouterr().err, "clock was stepped")
    assert line.split("]: ")[1].startswith("cam03/image_raw: header.stamp went back 1.900 s")


def test_a_camera_2_s_behind_from_the_start_is_reported_as_left_out(make_node, capfd) -> None:
    node = make_node()
    for i in range(300, 320):
        for name in FOUR:
            node._on_image(name, mask_image((i - 20 * (name == "cam03")) * FRAME))
    assert [k for k, _ in published(node)] == list(range(300, 320))
    assert set(node.problems.counts) == {"stamp-skew:cam03"}
    (line,) = warnings_about(capfd.readouterr().err, "behind the newest")
    assert "left out of the sets" in line


def test_a_loop_back_of_0_63_s_restarts_at_the_second_camera_losing_nothing(make_node) -> None:
    node = make_node()
    rng = np.random.default_rng(7)
    # The bag loops: after instant 309 the stamps go 0.63 s back, to 302.7.
    instants = [float(i) for i in range(300, 310)] + [i + 0.7 for i in range(302, 310)]
    for i in instants:
        for name in FOUR:
            node._on_image(name, mask_image(round(i * FRAME) + jitter_ns(rng)))
    node._publish(node.stage, node.stage.flush())
    assert node.resets == 1
    assert [round(s / FRAME, 1) for s in stamps(node)] == instants
    assert all(len(m.camera_names) == 4 for m in node.publisher.messages)
    assert node.problems.counts == {}


def stamps(node) -> list[int]:
    return [m.header.stamp.sec * SECOND + m.header.stamp.nanosec for m in node.publisher.messages]


@pytest.mark.parametrize("back", [1.5, 6.3], ids=["out-of-order", "as-far-as-a-loop"])
def test_one_camera_s_single_stamp_back_is_dropped_and_counted_not_a_reset(
    make_node, back
) -> None:
    node = make_node()
    for i in range(300, 310):
        for name in FOUR:
            stamp = (i - back) * FRAME if (name, i) == ("cam01", 305) else i * FRAME
            node._on_image(name, mask_image(round(stamp)))
    assert node.resets == 0
    assert node.problems.counts == {"stamp:cam01": 1}
    got = published(node)
    assert [k for k, _ in got] == list(range(300, 310))
    assert dict(got)[305] == ("cam00", "cam02", "cam03")


def test_a_camera_whose_images_change_size_is_left_out_and_the_others_go_on(make_node) -> None:
    # A resolution change of one camera mid-stream: its images are refused, not waited for.
    node = make_node()
    for i in range(300, 330):
        for name in FOUR:
            size = (16, 12) if name == "cam01" and 310 <= i < 320 else (32, 24)
            node._on_image(name, mask_image(i * FRAME, size=size))
    got = published(node)
    assert [k for k, _ in got] == list(range(300, 330))
    assert all(cameras == ("cam00", "cam02", "cam03") for k, cameras in got if 310 <= k < 320)
    assert node.problems.counts == {"image:cam01/image_raw.size": 10}
