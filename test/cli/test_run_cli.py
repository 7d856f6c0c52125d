"""``vgd run`` / ``vgd eval`` / ``vgd render`` end to end, and their answers to bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from vgd_ros.cli.main import main
from vgd_ros.core.evaluation.sequence_metrics import joint_motion_range
from vgd_ros.core.synthetic.scenes import build_scene
from vgd_ros.io.bag import BagReader
from vgd_ros.io.synth_bag import write_scene_bag


@pytest.fixture(scope="module")
def balls_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "balls"
    write_scene_bag("balls", path, cameras=4, frames=4, size=(160, 120), background_frames=3)
    return path


def test_run_eval_render(balls_bag, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(balls_bag), "--out", str(out), "--quiet"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 4
    with BagReader(out) as bag:
        topics = bag.topics()
        stamps = [m.log_time_ns for m in bag.messages(["ellipsoids"])]
        grid_stamps = [msg.header.stamp for _, msg in bag.read(["occupancy"])]
    for topic in ("occupancy", "occupied_voxels", "ellipsoids", "joints", "markers",
                  "loose_limbed_model", "model_markers", "ground_truth"):  # fmt: skip
        assert topics[topic].count >= 4, topic
    assert stamps == [s.sec * 1_000_000_000 + s.nanosec for s in grid_stamps]

    assert main(["eval", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("frames", "coverage", "mean_empty_ratio", "max_empty_ratio", "ari",
                "joint_recall", "joint_error_voxels", "ms_per_frame"):  # fmt: skip
        assert key in summary, key
    assert summary["frames"] == 4
    assert summary["reproduced"]
    assert summary["coverage"] > 0.8
    assert summary["ari"] > summary["baselines"]["kmeans"]["ari"] - 0.2
    assert set(summary["baselines"]) == {"kmeans", "gmm"}
    # The sequence metrics of the model: three balls, each its own part throughout.
    model = summary["model"]
    assert model["identity_switches"] == model["identity_switches_voxels"] == 0
    assert (model["parts"], model["connections"], model["tree_edit_distance"]) == (3, 0, 0)
    # Three bodies without joints: the articulated tree is the true one.
    assert (model["articulated_bodies"], model["rigid_joints"]) == (3, {})
    assert model["tree_edit_distance_articulated"] == 0
    assert model["tree_edit_distance_floor"] == model["tree_edit_distance_articulated_floor"] == 0
    assert model["ari_refined"] > 0.95

    pictures = tmp_path / "pictures"
    assert main(["render", str(out), "--input", str(balls_bag), "--out", str(pictures)]) == 0
    assert (pictures / "contact_sheet.png").stat().st_size > 1000
    assert len(list(pictures.glob("overlay_*.png"))) == 4 * 4  # 4 frames, 4 cameras
    assert len(list(pictures.glob("volume_*.png"))) == 4
    assert len(list(pictures.glob("model_*.png"))) == 4
    assert main(["render", str(out), "--input", str(balls_bag), "--out", str(pictures),
                 "--frames", "0"]) == 2  # fmt: skip
    assert "--frames must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("silhouettes", [False, True], ids=["nearest", "source-stamps"])
def test_a_jittered_bag_is_run_evaluated_and_rendered_whole(tmp_path, capsys, silhouettes):
    bag = write_scene_bag(
        "balls", tmp_path / "jittered", cameras=4, frames=4, size=(160, 120),
        background_frames=3, jitter_ms=3.0,
    )  # fmt: skip
    with BagReader(bag) as reader:
        truth = [m.log_time_ns for m in reader.messages(["ground_truth"])]
    out = tmp_path / "out"
    args = ["run", str(bag), "--out", str(out), "--quiet"] + ["--silhouettes"] * silhouettes
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 4  # the last set too
    with BagReader(out) as reader:
        stamps = [m.log_time_ns for m in reader.messages(["ellipsoids"])]
    assert not set(stamps) & set(truth)  # jitter: no frame is at its nominal instant
    assert max(stamps) > truth[-1] - 1e9 / 30 / 2  # the last frame is the last capture's

    assert main(["eval", str(out), "--json", "--no-baselines"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == 4
    assert summary["ari"] is not None
    assert summary["coverage"] > 0.8

    pictures = tmp_path / "pictures"
    assert main(["render", str(out), "--input", str(bag), "--out", str(pictures)]) == 0
    assert len(list(pictures.glob("overlay_*.png"))) == 4 * 4  # 4 frames, 4 cameras


def test_existing_output_is_refused_without_overwrite(balls_bag, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["run", str(balls_bag), "--out", str(out), "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"


@pytest.mark.parametrize("damage", ["missing", "no_camera"])
def test_bad_bags_give_one_line_and_exit_2(balls_bag, tmp_path, capsys, damage):
    bag = tmp_path / "bag"
    if damage != "missing":
        shutil.copytree(balls_bag, bag)
    if damage == "no_camera":
        text = (bag / "metadata.yaml").read_text()
        (bag / "metadata.yaml").write_text(text.replace("cam01/image_raw", "camXX/image_raw"))
    code = main(["run", str(bag), "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("vgd run: error:"), err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


@pytest.mark.parametrize("damage", ["no_metadata", "truncated"])
def test_a_damaged_bag_is_run_as_far_as_it_is_readable(balls_bag, tmp_path, capsys, damage):
    bag = tmp_path / "bag"
    shutil.copytree(balls_bag, bag)
    (mcap,) = bag.glob("*.mcap")
    if damage == "no_metadata":
        (bag / "metadata.yaml").unlink()
    else:
        mcap.write_bytes(mcap.read_bytes()[:-100])  # into the summary: every chunk is whole
    code = main(["run", str(bag), "--out", str(tmp_path / "o"), "--quiet"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0
    assert report["frames"] > 0
    with BagReader(bag) as damaged:
        (line,) = damaged.damage[-1:]
    if damage == "truncated":
        assert f"{mcap.name}: offset " in line, line
        assert "bytes skipped" in line
    else:
        assert "no metadata.yaml" in damaged.damage[0]


def _files(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("where", ["itself", "inside", "around"])
def test_run_never_writes_over_its_input(balls_bag, tmp_path, capsys, where):
    bag = tmp_path / "outer" / "bag"
    shutil.copytree(balls_bag, bag)
    before = _files(bag)
    out = {"itself": bag, "inside": bag / "out", "around": bag.parent}[where]
    assert main(["run", str(bag), "--out", str(out), "--overwrite", "--quiet"]) == 2
    assert "would overwrite the input bag" in capsys.readouterr().err
    assert _files(bag) == before


def test_overwrite_replaces_a_bag_but_never_a_folder_of_other_files(balls_bag, tmp_path, capsys):
    dataset = tmp_path / "dataset"
    dataset.mkdir()
    (dataset / "cam00_0001.png").write_bytes(b"precious")
    assert main(["run", str(balls_bag), "--out", str(dataset), "--overwrite", "--quiet"]) == 2
    assert "is not a bag (it holds 'cam00_0001.png'): not replacing it" in capsys.readouterr().err
    assert (dataset / "cam00_0001.png").read_bytes() == b"precious"
    out = tmp_path / "out"
    assert main(["run", str(balls_bag), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    (out / "metadata.yaml").unlink()  # a run killed before its writer finished
    assert main(["run", str(balls_bag), "--out", str(out), "--overwrite", "--quiet"]) == 0
    assert (out / "metadata.yaml").is_file()


def test_a_bag_recorded_with_absolute_topic_names_runs_the_same(balls_bag, tmp_path, capsys):
    from vgd_ros.io.bag import BagWriter

    absolute = tmp_path / "absolute"
    with BagReader(balls_bag) as source, BagWriter(absolute) as target:
        topics = source.topics()
        for name, summary in topics.items():
            target.add_topic("/" + name, summary.msgtype)
        for message in source.messages():
            target.write_raw("/" + message.topic, message.log_time_ns, message.raw)
    for bag, out in ((balls_bag, tmp_path / "a"), (absolute, tmp_path / "b")):
        assert main(["run", str(bag), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    with BagReader(tmp_path / "a") as a, BagReader(tmp_path / "b") as b:
        assert a.topics().keys() == b.topics().keys()
        for topic in ("ellipsoids", "loose_limbed_model", "ground_truth"):
            assert [m.raw for m in a.messages([topic])] == [m.raw for m in b.messages([topic])]
    pictures = tmp_path / "pictures"
    args = ["render", str(tmp_path / "b"), "--input", str(absolute), "--out", str(pictures)]
    assert main(args) == 0
    assert len(list(pictures.glob("overlay_*.png"))) == 4 * 4  # every camera found


def test_a_calibration_without_cameras_is_one_line(balls_bag, tmp_path, capsys):
    from vgd_ros.io.bag import BagWriter

    empty_rig = tmp_path / "empty_rig"
    with BagReader(balls_bag) as source, BagWriter(empty_rig) as target:
        calibration = next(msg for _, msg in source.read(["rig_calibration"]))
        calibration.camera_names, calibration.camera_infos, calibration.camera_poses = [], [], []
        target.add_topic("rig_calibration", source.topics()["rig_calibration"].msgtype)
        target.write("rig_calibration", source.start_ns, calibration)
    assert main(["run", str(empty_rig), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "rig_calibration: rig calibration lists no camera" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("node", ["camera_ingest", "occupancy_fusion"])
def test_a_calibration_in_another_frame_than_the_config_s_is_one_line(
    balls_bag, tmp_path, capsys, node
):
    config = tmp_path / "map.yaml"
    config.write_text(f"{node}:\n  ros__parameters:\n    frame_id: map\n")
    out = tmp_path / "o"
    args = ["run", str(balls_bag), "--out", str(out), "--config", str(config), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"header.frame_id 'world' is not the world frame 'map' of {node}.frame_id" in err[0]
    assert not out.exists()


def test_eval_every_below_one_is_one_line(balls_bag, capsys):
    assert main(["eval", str(balls_bag), "--every", "0"]) == 2
    assert capsys.readouterr().err.strip() == "vgd eval: error: --every must be >= 1, got 0"


def test_eval_table_ends_with_the_sequence_means(balls_bag, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(balls_bag), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(out), "--no-baselines"]) == 0
    printed = capsys.readouterr().out
    table, summary = printed.split("\n\n", 1)
    summary = json.loads(summary)
    header, *lines = table.splitlines()
    *frames, means = [line.split() for line in lines]
    assert len(frames) == summary["frames"] == 4
    # Cells are one word each; of the titles, "max empty" is two.
    titles = header.replace("max empty", "max_empty").split()
    column = {title: titles.index(title) for title in ("ellipsoids", "count/parts", "bridging")}
    assert means[0] == "mean"
    # Three balls apart from each other: no bridge; the means are the summary's.
    assert [f[column["bridging"]] for f in frames] == ["0"] * 4
    assert means[column["bridging"]] == f"{summary['bridging_per_frame']:.2f}" == "0.00"
    assert means[column["count/parts"]] == f"{summary['count_ratio']:.2f}"
    assert means[column["ellipsoids"]] == f"{summary['ellipsoids']:.1f}"


def test_eval_report_into_a_missing_folder_is_one_line(balls_bag, tmp_path, capsys):
    report = tmp_path / "missing" / "ellipsoids.json"
    assert main(["eval", str(balls_bag), "--ellipsoids", str(report)]) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert err == (
        f"vgd eval: error: --ellipsoids: no folder {str(report.parent)!r} to write the report in"
    )


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_eval_bad_articulation_threshold_is_one_line(balls_bag, capsys, value):
    assert main(["eval", str(balls_bag), "--articulation-deg", value]) == 2
    assert capsys.readouterr().err.strip() == (
        f"vgd eval: error: --articulation-deg must be finite and >= 0, got {float(value)}"
    )


def test_eval_with_another_config_than_the_run_s_warns(balls_bag, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(balls_bag), "--out", str(out), "--quiet"]) == 0
    other = tmp_path / "other.yaml"
    other.write_text("decomposition:\n  ros__parameters:\n    decomposition.min_voxels: 100000\n")
    capsys.readouterr()
    assert main(["eval", str(out), "--json", "--no-baselines", "--config", str(other)]) == 0
    captured = capsys.readouterr()
    assert not json.loads(captured.out)["reproduced"]
    assert "does not reproduce the run's ellipsoids" in captured.err
    assert main(["eval", str(out), "--json", "--no-baselines"]) == 0
    assert "warning" not in capsys.readouterr().err


def _truth_stamps(path) -> list[int]:
    with BagReader(path) as bag:
        return [m.log_time_ns for m in bag.messages(["ground_truth"])]


def _frame_stamps(path) -> list[int]:
    with BagReader(path) as bag:
        return [m.log_time_ns for m in bag.messages(["ellipsoids"])]


def test_a_run_cut_short_holds_the_ground_truth_of_its_frames_only(
    balls_bag, tmp_path, monkeypatch
):
    from vgd_ros.config import load_config
    from vgd_ros.runner import Pipeline, run_bag

    full = tmp_path / "full"
    run_bag(balls_bag, full, load_config(), progress=False)
    assert _truth_stamps(full) == _truth_stamps(balls_bag)
    short = tmp_path / "short"
    run_bag(balls_bag, short, load_config(), progress=False, max_frames=2)
    frames = _frame_stamps(short)
    assert len(frames) == 2
    assert _truth_stamps(short) == [s for s in _truth_stamps(balls_bag) if s <= frames[-1]]
    # Ctrl-C during the third frame: the bag ends with the second.
    process, calls = Pipeline.process, []

    def interrupted(self, silhouettes):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return process(self, silhouettes)

    monkeypatch.setattr(Pipeline, "process", interrupted)
    cut = tmp_path / "cut"
    assert run_bag(balls_bag, cut, load_config(), progress=False).interrupted
    assert _frame_stamps(cut) == frames
    assert _truth_stamps(cut) == _truth_stamps(short)


def test_render_refuses_an_input_bag_of_another_rig(balls_bag, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["run", str(balls_bag), "--out", str(run), "--quiet"]) == 0
    other = tmp_path / "other"
    write_scene_bag("balls", other, cameras=3, frames=2, size=(160, 120), background_frames=1)
    pictures = tmp_path / "pictures"
    args = ["render", str(run), "--input", str(other), "--out", str(pictures)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "is not the capture of run" in err[0]
    assert not pictures.exists()


def test_render_replaces_earlier_pictures_only_when_asked_and_never_writes_into_a_bag(
    balls_bag, tmp_path, capsys
):
    run = tmp_path / "run"
    assert main(["run", str(balls_bag), "--out", str(run), "--quiet"]) == 0
    pictures = tmp_path / "pictures"
    render = ["render", str(run), "--input", str(balls_bag), "--out", str(pictures)]
    assert main([*render, "--frames", "4"]) == 0
    before = sorted(p.name for p in pictures.iterdir())
    capsys.readouterr()
    assert main([*render, "--frames", "2"]) == 2
    assert capsys.readouterr().err.strip().endswith("holds pictures already (use --overwrite)")
    assert sorted(p.name for p in pictures.iterdir()) == before
    # With --overwrite the earlier frames' pictures go: only this render's are left.
    assert main([*render, "--frames", "2", "--overwrite"]) == 0
    written = capsys.readouterr().out
    assert len(list(pictures.iterdir())) == int(written.split()[0]) < len(before)
    # Pictures of the user's are never removed, --overwrite or not.
    (pictures / "000.png").write_bytes(b"an image of the user's")
    assert main([*render, "--overwrite"]) == 2
    assert "holds '000.png' and is not a folder of pictures" in capsys.readouterr().err
    assert (pictures / "000.png").exists()
    # A bag folder is never written into, --overwrite or not.
    into_bag = ["render", str(run), "--input", str(balls_bag), "--out", str(run), "--overwrite"]
    assert main(into_bag) == 2
    assert "holds 'metadata.yaml' and is not a folder of pictures" in capsys.readouterr().err
    assert not list(run.glob("*.png"))


def test_an_output_that_cannot_be_created_is_one_line(balls_bag, tmp_path, capsys):
    blocker = tmp_path / "afile"
    blocker.write_text("not a folder")
    for args in (
        ["run", str(balls_bag), "--out", str(blocker / "sub"), "--quiet"],
        ["synth", "balls", "--out", str(blocker / "sub"), "--frames", "1"],
    ):
        assert main(args) == 2, args
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert f"cannot create output bag {str(blocker / 'sub')!r}" in line


def test_render_refuses_another_capture_of_the_same_rig(balls_bag, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["run", str(balls_bag), "--out", str(run), "--quiet"]) == 0
    # The same scene, rig and seed, recorded at another frame rate: no image of the run's frames.
    other = write_scene_bag(
        "balls", tmp_path / "other", cameras=4, frames=4, size=(160, 120), background_frames=3,
        fps=7.0,
    )  # fmt: skip
    pictures = tmp_path / "pictures"
    assert main(["render", str(run), "--input", str(other), "--out", str(pictures)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "none of its images is of a frame of the run" in err[0]
    assert not pictures.exists()


def test_eval_scores_the_articulated_tree_of_a_dancer(tmp_path, capsys):
    bag = write_scene_bag(
        "dancer", tmp_path / "dancer", cameras=4, frames=4, size=(160, 120), background_frames=3
    )
    out = tmp_path / "run"
    assert main(["run", str(bag), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    report = tmp_path / "ellipsoids.json"
    assert main(["eval", str(out), "--json", "--no-baselines", "--ellipsoids", str(report)]) == 0
    summary = json.loads(capsys.readouterr().out)
    model = summary["model"]
    _check_ellipsoid_report(json.loads(report.read_text())["frames"], summary)
    # The joints that moved less than 5° over the bag's four frames, with their ranges, as the
    # scene's own ground truth gives them (the bag samples it at 30 frames/s).
    scene = build_scene("dancer")
    frames = [scene.ground_truth(i / 30.0, stamp_ns=i) for i in range(4)]

    def relative(f, p):
        return f.parts[p.parent_id].rotation.T @ f.parts[p.id].rotation

    ranges = {
        p.name: np.degrees(joint_motion_range([relative(f, p) for f in frames]))
        for p in frames[0].parts
        if p.parent_id != p.id
    }
    expected = {name: round(float(r), 1) for name, r in ranges.items() if r < 5.0}
    # The wrists never move; over four frames the forearms and others move less than 5° too.
    assert expected["left_hand"] == expected["right_hand"] == 0.0
    assert len(expected) > 2
    assert model["rigid_joints"] == expected
    assert model["articulated_bodies"] == 15 - len(expected)
    # With every joint articulated the two trees, and their distances, are the same.
    assert main(["eval", str(out), "--json", "--no-baselines", "--articulation-deg", "0"]) == 0
    every_joint = json.loads(capsys.readouterr().out)["model"]
    assert (every_joint["rigid_joints"], every_joint["articulated_bodies"]) == ({}, 15)
    assert every_joint["tree_edit_distance_articulated"] == every_joint["tree_edit_distance"]
    floor = every_joint["tree_edit_distance_floor"]
    assert every_joint["tree_edit_distance_articulated_floor"] == floor
    # Scored against the true parts themselves, the articulated ARIs are the plain ones; with
    # rigid joints they differ (the truth has fewer, larger bodies).
    assert every_joint["ari_refined_articulated"] == every_joint["ari_refined"]
    assert every_joint["ari_per_frame_articulated"] == every_joint["ari_per_frame"]
    assert model["ari_refined_articulated"] != model["ari_refined"]
    assert model["ari_per_frame_articulated"] != model["ari_per_frame"]


def _check_ellipsoid_report(frames: list[dict], summary: dict) -> None:
    """The per-ellipsoid report of a dancer run agrees with itself and with the summary."""
    scene = build_scene("dancer")
    names = scene.part_names()
    parent = {p.name: names[p.parent_id] for p in scene.ground_truth(0.0, stamp_ns=0).parts}
    assert len(frames) == summary["frames"] == 4
    for frame in frames:
        assert frame["ellipsoids"], frame["stamp_ns"]
        bridging = branches = 0
        for e in frame["ellipsoids"]:
            shares = sum(p["share"] for p in e["parts"]) + e["outside_share"]
            assert shares == pytest.approx(1.0, abs=5e-3 * (1 + len(e["parts"])))
            assert sum(p["n_voxels"] for p in e["parts"]) <= e["n_voxels"]
            held = {p["name"] for p in e["parts"] if p["of_part"] >= 0.2}
            for a, b, kind in e["bridges"]:
                assert {a, b} <= held
                assert b != parent[a]
                assert a != parent[b]
                assert kind in ("branches", "chain")
            bridging += bool(e["bridges"])
            branches += any(kind == "branches" for *_, kind in e["bridges"])
        assert frame["bridging"] == bridging
        assert frame["bridging_branches"] == branches
        # The report rounds to 3 decimals.
        assert frame["count_ratio"] == pytest.approx(
            len(frame["ellipsoids"]) / frame["true_parts"], abs=5e-4
        )
    assert summary["bridging_per_frame"] == pytest.approx(np.mean([f["bridging"] for f in frames]))
    assert summary["max_bridging"] == max(f["bridging"] for f in frames)
    branches = np.mean([f["bridging_branches"] for f in frames])
    assert summary["bridging_branches_per_frame"] == pytest.approx(branches)
    ratios = [f["count_ratio"] for f in frames]
    assert summary["count_ratio"] == pytest.approx(np.mean(ratios), abs=5e-4)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["run", "{bag}", "--out", "{tmp}/o", "--max-frames", "0"], "--max-frames must be >= 1"),
        (["synth", "balls", "--out", "{tmp}/o", "--seed", "-1"], "--seed must be an integer >= 0"),
        (["synth", "balls", "--out", "{tmp}/o", "--noise", "-2"], "--noise must be finite and >="),
    ],
)
def test_bad_counts_and_seeds_are_one_line(balls_bag, tmp_path, capsys, args, line):
    filled = [a.format(bag=balls_bag, tmp=tmp_path) for a in args]
    assert main(filled) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert line in err
    assert not (tmp_path / "o").exists()


def test_a_run_that_finds_nothing_says_so(tmp_path, capsys):
    # Three cameras: no voxel reaches the fusion threshold, every grid is empty.
    bag = write_scene_bag(
        "balls", tmp_path / "three", cameras=3, frames=2, size=(160, 120), background_frames=2
    )
    out = tmp_path / "run"
    assert main(["run", str(bag), "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["empty_frames"] == report["frames"] == 2
    warnings = [line for line in captured.err.splitlines() if "warning" in line]
    (line,) = [w for w in warnings if "the rig has 3 cameras" in w]
    # 3 views of P_D 0.99 against P_FA 0.5: 1 / (1 + (0.5 / 0.99)^3), under the threshold 0.9.
    assert "needs the votes of 4 to reach fusion.threshold 0.9" in line
    assert "at most P = 0.886" in line
    assert not any("no ellipsoid in any" in w for w in warnings)  # the one cause, said once
    assert main(["eval", str(out), "--json", "--no-baselines"]) == 0
    captured = capsys.readouterr()
    assert "warning: no frame has an ellipsoid" in captured.err
    # Empty grids are not scored: no coverage or ARI of 1.0 for a run that found nothing.
    summary = json.loads(captured.out)
    assert summary["coverage"] is None
    assert summary["ari"] is None
    assert summary["model"]["ari_refined"] is None
    assert summary["model"]["ari_per_frame"] is None


def test_a_run_whose_grid_misses_the_objects_says_where_to_look(balls_bag, tmp_path, capsys):
    config = tmp_path / "elsewhere.yaml"
    config.write_text(
        "/**/occupancy_fusion:\n  ros__parameters:\n"
        "    grid_min: [5.0, 5.0, 0.0]\n    grid_max: [6.0, 6.0, 1.0]\n"
    )
    out = tmp_path / "run"
    assert (
        main(["run", str(balls_bag), "--out", str(out), "--config", str(config), "--quiet"]) == 0
    )
    err = capsys.readouterr().err
    assert "warning: no ellipsoid in any of the 4 frames" in err
    assert f"vgd bounds {balls_bag}" in err
    assert "the rig has" not in err


def test_run_leaves_out_the_sets_too_thin_to_carve(tmp_path, capsys):
    # Four cameras that each lose a third of their images: the instants with three of them
    # form partial sets (ingest.min_cameras 0.75), which the fusion cannot fill (it needs four
    # views at threshold 0.9). They are counted and left out, not written as empty grids.
    bag = tmp_path / "drops"
    synth = ["synth", "balls", "--out", str(bag), "--cameras", "4", "--size", "160x120"]
    assert main([*synth, "--frames", "12", "--drop-rate", "0.3", "--seed", "3", "--quiet"]) == 0
    out = tmp_path / "run"
    capsys.readouterr()
    assert main(["run", str(bag), "--out", str(out), "--quiet"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["counters"]["thin_sets"] > 0
    (line,) = [x for x in captured.err.splitlines() if "could fill no voxel" in x]
    assert f"{summary['counters']['thin_sets']} of {summary['counters']['sets']} sets" in line
    assert "it needs 4 at fusion.threshold 0.9" in line
    assert summary["counters"]["thin_sets"] <= summary["counters"]["partial_sets"]
    assert summary["empty_frames"] == 0
    with BagReader(out) as bag:
        assert bag.topics()["occupancy"].count == summary["frames"]


def test_a_stop_request_ends_the_run_after_the_image_in_hand(balls_bag, tmp_path):
    # What vgd run's signal handler asks for: no exception, so none can surface from inside a
    # compiled kernel; the run ends after the image that asked, its frames written.
    from vgd_ros.config import load_config
    from vgd_ros.runner import run_bag

    run_bag(balls_bag, tmp_path / "full", load_config(), progress=False)
    full = _frame_stamps(tmp_path / "full")
    asked = []
    stopped = run_bag(
        balls_bag, tmp_path / "stopped", load_config(), progress=False,
        stop=lambda: asked.append(1) or len(asked) >= 20,
    )  # fmt: skip
    assert stopped.interrupted
    assert stopped.images == 20
    assert 0 < stopped.frames < len(full)
    assert _frame_stamps(tmp_path / "stopped") == full[: stopped.frames]


def test_the_ingest_process_writes_the_bag_the_ingest_in_line_writes(balls_bag, tmp_path):
    from vgd_ros.config import load_config
    from vgd_ros.runner import run_bag

    summaries, contents = [], []
    for in_process in (False, True):
        out = tmp_path / f"out-{in_process}"
        summary = run_bag(balls_bag, out, load_config(), progress=False, ingest_process=in_process)
        summaries.append((summary.frames, summary.images, summary.sync, summary.thin_sets))
        with BagReader(out) as bag:
            contents.append([(m.topic, m.log_time_ns, m.raw) for m in bag.messages()])
    assert summaries[0] == summaries[1]
    assert summaries[0][0] == 4
    assert contents[0] == contents[1]


@pytest.mark.parametrize("in_process", [False, True])
def test_an_image_of_the_wrong_size_ends_the_run_with_its_topic(balls_bag, tmp_path, in_process):
    from vgd_ros.config import load_config
    from vgd_ros.conversions.camera import array_to_image
    from vgd_ros.errors import BagError
    from vgd_ros.io.bag import BagWriter
    from vgd_ros.runner import run_bag

    bad = tmp_path / "bad"
    with BagReader(balls_bag) as source, BagWriter(bad) as target:
        for name, summary in source.topics().items():
            target.add_topic(name, summary.msgtype)
        images = 0
        for message in source.messages():
            if message.topic == "cam02/image_raw" and (images := images + 1) == 5:
                small = np.zeros((6, 8, 3), np.uint8)
                stamp = message.log_time_ns
                image = array_to_image(small, encoding="bgr8", stamp_ns=stamp, frame_id="cam02")
                target.write(message.topic, message.log_time_ns, image)
            else:
                target.write_raw(message.topic, message.log_time_ns, message.raw)
    with pytest.raises(BagError, match=r"^cam02/image_raw: .*8x6"):
        run_bag(bad, tmp_path / "out", load_config(), progress=False, ingest_process=in_process)
    with BagReader(tmp_path / "out") as written:  # the frames before it are kept
        assert written.topics()["ellipsoids"].count >= 1


def test_an_error_the_ingest_process_cannot_pickle_still_ends_the_run(
    balls_bag, tmp_path, monkeypatch
):
    from vgd_ros.config import load_config
    from vgd_ros.runner import Pipeline, run_bag

    class LocalError(Exception):  # a local class: its instances cannot be pickled
        pass

    def broken(self, camera, stamp_ns, pixels):
        raise LocalError("the kernel broke")

    monkeypatch.setattr(Pipeline, "ingest_image", broken)
    with pytest.raises(RuntimeError, match="LocalError: the kernel broke"):
        run_bag(balls_bag, tmp_path / "out", load_config(), progress=False, ingest_process=True)
