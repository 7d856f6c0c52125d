"""A graph is ready before it listens: every kernel its callbacks call was compiled (or loaded from
numba's cache) while the nodes were built, and each node said "ready" once."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import next_domain_id

from vgd_ros.io.synth_bag import write_scene_bag
from vgd_ros.warmup import warm_up

pytestmark = pytest.mark.ros

# A fresh interpreter: no kernel is compiled in it before the nodes are built.
_REPLAY = """
import json, sys
import numba
from vgd_ros.testing import GraphHarness

def signatures():
    found = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("vgd_ros"):
            continue
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.dispatcher.Dispatcher):
                found[f"{name}.{attr}"] = sorted(str(s) for s in value.signatures)
    return found

with GraphHarness(domain_id=int(sys.argv[1])) as graph:
    built = signatures()
    graph.replay(sys.argv[2])
    replayed = signatures()
print(json.dumps({"built": built, "replayed": replayed, "frames": len(graph.outputs.models)}))
"""


@pytest.fixture(scope="module")
def dancer_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("warm") / "dancer"
    write_scene_bag("dancer", path, cameras=4, frames=3, size=(160, 120), background_frames=2)
    return path


def test_no_kernel_is_compiled_after_the_nodes_are_ready(dancer_bag):
    warm_up()  # fills the cache first, as make setup does, so the child only loads
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    out = subprocess.run(
        [sys.executable, "-c", _REPLAY, env["ROS_DOMAIN_ID"], str(dancer_bag)],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["frames"] >= 2
    used = {name for name, sigs in result["replayed"].items() if sigs}
    assert used  # the replay ran the compiled stages
    assert result["replayed"] == result["built"]  # nothing compiled once the graph listened
    ready = [line for line in out.stderr.splitlines() if "]: ready" in line]
    for node in ("camera_ingest", "occupancy_fusion", "decomposition", "loose_limbed_model"):
        assert sum(f"[{node}]" in line for line in ready) == 1, out.stderr
