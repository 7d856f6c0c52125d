"""vgd info: topics with types, counts and QoS, and the rig calibration of a bag."""

from __future__ import annotations

from pathlib import Path

from vgd_ros.cli.main import main
from vgd_ros.io.synth_bag import write_scene_bag


def test_info_prints_topics_counts_and_rig(tmp_path: Path, capsys) -> None:
    bag = write_scene_bag(
        "balls", tmp_path / "bag", cameras=2, frames=3, size=(48, 32), background_frames=1
    )
    assert main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any(line.startswith("Storage id:") and "mcap" in line for line in lines)
    assert any(line.startswith("Messages:") and line.split()[-1] == "21" for line in lines)
    assert "Duration:          0.100000000s" in out
    rows = {line.split()[0]: line.split() for line in lines if line.startswith("  ")}
    assert rows["cam01/image_raw"][1:3] == ["sensor_msgs/msg/Image", "4"]
    assert rows["ground_truth"][1:3] == ["vgd_msgs/msg/GroundTruth", "4"]
    assert rows["rig_calibration"][2] == "1"
    assert "transient_local" in " ".join(rows["rig_calibration"])
    assert "best_effort" in " ".join(rows["cam00/camera_info"])
    assert "2 cameras in 'world', image_kind frames" in out
    assert "Background until:  Nov 14 2023 22:13:20.016666666 UTC" in out  # frame 1 - P/2
    assert rows["cam00"][1] == "48x32"


def test_info_on_a_missing_bag_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["info", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "does not exist" in err
