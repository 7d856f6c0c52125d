"""The examples run against the in-process graph (GraphHarness), so they cannot rot."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from conftest import next_domain_id

from vgd_ros.config import load_config
from vgd_ros.core.synthetic.rig import camera_ring
from vgd_ros.io.synth_bag import write_scene_bag
from vgd_ros.runner import run_bag
from vgd_ros.testing import GraphHarness

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load_example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while it runs
    spec.loader.exec_module(module)
    return module


def wait_for(condition, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.01)


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("examples") / "dancer"
    write_scene_bag("dancer", path, cameras=4, frames=3, size=(160, 120), background_frames=3)
    # The offline run compiles the kernels in this process: with a cold numba cache that takes
    # longer than the harness waits for a frame.
    run_bag(path, path.parent / "offline", load_config(), progress=False)
    return path


def test_tracker_client_pairs_every_frame_and_gets_the_latched_model(small_bag) -> None:
    tracker = load_example("tracker_client")
    frames = []
    with GraphHarness(domain_id=next_domain_id()) as graph:
        client = graph.add_node(tracker.TrackerClient(frames.append, context=graph.context))
        live = graph.replay(small_bag)
        wait_for(lambda: len(frames) >= len(live.models), "the tracker's frames")
        # A tracker started after the last frame still gets the latest model (latched).
        late = graph.add_node(tracker.TrackerClient(frames.append, context=graph.context))
        wait_for(lambda: late.latest_model is not None, "the latched model")

    assert len(live.models) >= 2
    assert [f.stamp_ns for f in frames] == sorted(live.models)
    for frame in frames:
        assert tracker.stamp_ns(frame.ellipsoids) == tracker.stamp_ns(frame.joints)
        assert [p.id for p in frame.model.parts] == [
            p.id for p in live.models[frame.stamp_ns].parts
        ]
        assert len(frame.ellipsoids.ellipsoids) == len(live.ellipsoids[frame.stamp_ns].ellipsoids)
    assert tracker.stamp_ns(late.latest_model) == max(live.models)
    assert client.latest_model is not None
    last = frames[-1]
    text = tracker.describe(last)
    assert f"{len(last.model.parts)} parts {[p.id for p in last.model.parts]}" in text
    assert text.count("joint of ellipsoids") == len(last.joints.joints)
    for part in last.model.parts:
        assert f"  part {part.id}" in text
        assert set(part.ellipsoid_ids) <= {e.id for e in last.ellipsoids.ellipsoids}


def write_calibration_list(path: Path, *, with_size: bool) -> list[str]:
    rig = camera_ring(3, size=(160, 120), center=np.zeros(3), radius=1.0)
    lines = []
    for cam in rig.cameras:
        numbers = [*cam.K.ravel(), *cam.R.ravel(), *cam.t]
        size = f" {cam.width} {cam.height}" if with_size else ""
        lines.append(f"{cam.name} " + " ".join(repr(float(x)) for x in numbers) + size)
    path.write_text("\n".join(lines) + "\n")
    return list(rig.names)
