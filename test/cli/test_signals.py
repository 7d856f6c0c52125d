"""``vgd run`` stopped by a real signal in a real process: SIGTERM ends it as Ctrl-C does (bag
closed, exit 143), SIGKILL leaves a bag that is read up to its last whole chunk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from vgd_ros.io.bag import BagReader
from vgd_ros.io.synth_bag import write_scene_bag

pytestmark = pytest.mark.ros

#: Long enough that the run is still going when the signal comes (about 5 frames/s here).
FRAMES = 40


@pytest.fixture(scope="module")
def long_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("signals") / "balls"
    write_scene_bag("balls", path, cameras=4, frames=FRAMES, size=(160, 120), background_frames=3)
    return path


def written(out: Path) -> int:
    """Messages the output's metadata.yaml counts so far (0 before the first chunk)."""
    try:
        info = yaml.safe_load((out / "metadata.yaml").read_text())
        return int(info["rosbag2_bagfile_information"]["message_count"])
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return 0


def start_run(bag: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "vgd_ros.cli.main", "run", str(bag), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def signal_mid_run(process: subprocess.Popen, out: Path, signum: int) -> None:
    """Send ``signum`` once the run has put out its first chunks, not before."""
    deadline = time.monotonic() + 120
    while written(out) < 20 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    if process.poll() is not None:
        pytest.fail(f"the run ended before the signal: {process.communicate()[1][-500:]}")
    process.send_signal(signum)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_close_the_bag(long_bag, tmp_path, signum) -> None:
    # The handler asks the run to stop after the image in hand: raised inside it, the interrupt
    # could come out of a compiled kernel as numba's SystemError (exit 1, no summary).
    out = tmp_path / "out"
    process = start_run(long_bag, out)
    signal_mid_run(process, out, signum)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + signum, stderr
    assert '"interrupted": true' in stdout
    with BagReader(out) as bag:
        assert bag.damage == []
        frames = bag.topics()["ellipsoids"].count
    assert 0 < frames < FRAMES


def test_after_sigkill_the_bag_is_read_up_to_its_last_chunk(long_bag, tmp_path) -> None:
    out = tmp_path / "out"
    process = start_run(long_bag, out)
    signal_mid_run(process, out, signal.SIGKILL)
    process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL
    counted = written(out)
    with BagReader(out) as bag:
        (line,) = bag.damage
        read = sum(t.count for t in bag.topics().values())
        models = [msg for _, msg in bag.read(["loose_limbed_model"])]
    assert f"{out.name}.mcap: offset " in line
    assert read >= counted > 0  # every chunk metadata.yaml had counted is there
    assert models
