"""vgd demo's capture: written under its final name, never visible before it is complete."""

from __future__ import annotations

from pathlib import Path

import yaml

from vgd_ros.cli.demo import synthesize_capture
from vgd_ros.io.bag import BagReader


def test_demo_capture_is_named_after_its_folder(tmp_path: Path) -> None:
    data = tmp_path / "data" / "demo_dancer"
    assert (
        synthesize_capture(data, cameras=2, frames=2, size=(48, 32), background_frames=1) == data
    )
    assert sorted(p.name for p in data.iterdir()) == ["demo_dancer.mcap", "metadata.yaml"]
    info = yaml.safe_load((data / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["demo_dancer.mcap"]
    assert [p.name for p in data.parent.iterdir()] == ["demo_dancer"]  # no staging folder left
    with BagReader(data) as bag:
        assert bag.topic_name("rig_calibration") == "rig_calibration"


def test_demo_capture_replaces_a_staging_folder_left_by_an_interrupted_run(tmp_path: Path) -> None:
    data = tmp_path / "demo_dancer"
    stale = tmp_path / ".demo_dancer.partial" / "demo_dancer"
    stale.mkdir(parents=True)
    (stale / "demo_dancer.mcap").write_bytes(b"truncated")
    synthesize_capture(data, cameras=2, frames=1, size=(48, 32), background_frames=1)
    assert (data / "metadata.yaml").is_file()
    assert not (tmp_path / ".demo_dancer.partial").exists()
