"""The live node graph, fed a bag through real DDS, gives what ``vgd run`` gives."""

from __future__ import annotations

import pytest
from conftest import next_domain_id
from msg_samples import assert_same_fields

from vgd_ros.config import load_config
from vgd_ros.io.bag import BagReader, BagWriter
from vgd_ros.io.synth_bag import write_scene_bag
from vgd_ros.runner import run_bag
from vgd_ros.testing import GraphHarness


@pytest.fixture(scope="module", params=["clean", "jittered_and_dropping"])
def small_bag(tmp_path_factory, request):
    path = tmp_path_factory.mktemp("graph") / "dancer"
    # Jitter spreads a capture's images over several stamps and drops leave cameras out, so the
    # synchronizer forms sets across stamps and from fewer cameras (seed 1 drops three images).
    realism = {"jitter_ms": 3.0, "drop_rate": 0.1} if request.param != "clean" else {}
    write_scene_bag(
        "dancer", path, cameras=4, frames=4, size=(160, 120), background_frames=3, seed=1,
        **realism,
    )  # fmt: skip
    return path


def test_live_graph_equals_offline_runner(small_bag, tmp_path):
    offline = tmp_path / "offline"
    summary = run_bag(small_bag, offline, load_config(), progress=False)
    assert summary.frames >= 3
    with BagReader(offline) as bag:
        expected = {t: {m.log_time_ns: msg for m, msg in bag.read([t])} for t in
                    ("ellipsoids", "joints", "loose_limbed_model", "part_voxels")}  # fmt: skip

    with GraphHarness(domain_id=next_domain_id()) as graph:
        live = graph.replay(small_bag)

    assert sorted(live.ellipsoids) == sorted(expected["ellipsoids"])
    assert any(len(m.ellipsoids) for m in live.ellipsoids.values())
    for stamp, msg in expected["ellipsoids"].items():
        assert_same_fields(msg, live.ellipsoids[stamp], f"ellipsoids@{stamp}")
        assert_same_fields(expected["joints"][stamp], live.joints[stamp], f"joints@{stamp}")
        assert_same_fields(
            expected["loose_limbed_model"][stamp], live.models[stamp], f"model@{stamp}"
        )
        assert_same_fields(
            expected["part_voxels"][stamp], live.part_voxels[stamp], f"part_voxels@{stamp}"
        )
    assert any(m.width for m in live.part_voxels.values())


def test_a_camera_losing_a_quarter_of_its_images_costs_no_instant_live_or_offline(tmp_path):
    full = tmp_path / "full"
    # Five cameras: a set of four (ingest.min_cameras 0.75) is one the fusion can fill (it
    # needs four views at threshold 0.9).
    write_scene_bag("dancer", full, cameras=5, frames=12, size=(160, 120), background_frames=3)
    # A quarter of cam02's images of the subject lost (its first three learn the background).
    lossy, lost = tmp_path / "lossy", 0
    with BagReader(full) as bag, BagWriter(lossy) as out:
        for topic, info in bag.topics().items():
            out.add_topic(topic, info.msgtype, info.qos[0])
        seen = 0
        for message in bag.messages():
            if message.topic == "cam02/image_raw":
                seen += 1
                if seen in (5, 8, 11):
                    lost += 1
                    continue
            out.write_raw(message.topic, message.log_time_ns, message.raw)
    clean = run_bag(full, tmp_path / "clean", load_config(), progress=False)
    summary = run_bag(lossy, tmp_path / "offline", load_config(), progress=False)
    assert lost == 3
    assert summary.frames == clean.frames == 12
    assert summary.sync.partial_sets == summary.sync.streams["cam02"].left_out == lost
    with BagReader(tmp_path / "offline") as bag:
        expected = {m.log_time_ns: msg for m, msg in bag.read(["ellipsoids"])}
    with GraphHarness(domain_id=next_domain_id()) as graph:
        live = graph.replay(lossy)
    assert sorted(live.ellipsoids) == sorted(expected)
    for stamp, msg in expected.items():
        assert_same_fields(msg, live.ellipsoids[stamp], f"ellipsoids@{stamp}")
