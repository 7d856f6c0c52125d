"""``vgd play`` → ``vgd record`` through real DDS: same bytes, same order, the recorded QoS.

The in-process tests run the player and the recorder — the classes behind both commands — on one
context with its own domain id; the subprocess test runs the commands themselves and stops them
with SIGINT and SIGTERM.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from itertools import pairwise
from statistics import median

import pytest
import yaml
from conftest import next_domain_id

from vgd_ros.cli.main import main
from vgd_ros.io.bag import BagReader, BagWriter
from vgd_ros.io.player import BagPlayer, PlayOptions
from vgd_ros.io.recorder import TopicRecorder
from vgd_ros.io.synth_bag import write_scene_bag

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory):
    """2 cameras, 6 frames at 30 fps (0.17 s), 32×24 images: 31 messages on 6 topics."""
    path = tmp_path_factory.mktemp("play") / "balls"
    write_scene_bag("balls", path, cameras=2, frames=4, size=(32, 24), background_frames=2)
    return path


def _messages(path) -> dict[str, list[tuple[int, bytes]]]:
    """(log time, raw CDR) per topic, in log-time order."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with BagReader(path) as bag:
        for message in bag.messages():
            out.setdefault(message.topic, []).append((message.log_time_ns, message.raw))
    return out


@contextmanager
def _live(out, topics) -> Iterator[tuple[object, TopicRecorder]]:
    """A player node and a recorder spinning in a thread, on a context of their own."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    player_node = rclpy.create_node("test_player", context=context)
    recorder_node = rclpy.create_node("test_recorder", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder_node)
    stop = threading.Event()
    try:
        with BagWriter(out) as writer:
            recorder = TopicRecorder(recorder_node, writer, topics)
            spinner = threading.Thread(target=recorder.spin, args=(executor, stop.is_set))
            spinner.start()
            try:
                yield player_node, recorder
            finally:
                stop.set()
                spinner.join(timeout=10)
    finally:
        executor.shutdown()
        player_node.destroy_node()
        recorder_node.destroy_node()
        context.try_shutdown()


def _wait_for(condition, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def _count(recorder: TopicRecorder, topic: str) -> int:
    recorded = recorder.recorded.get(topic)
    return 0 if recorded is None else recorded.messages


def test_play_then_record_gives_the_same_bytes_in_the_same_order(tiny_bag, tmp_path):
    source = _messages(tiny_bag)
    total = sum(len(v) for v in source.values())
    out = tmp_path / "recorded"
    with _live(out, list(source)) as (node, recorder):
        options = PlayOptions(wait_for=1, wait_timeout_s=20)
        with BagPlayer(tiny_bag, node, options) as player:
            summary = player.play()
        assert summary.messages == total
        assert not summary.interrupted
        assert summary.unmatched == []
        assert _wait_for(lambda: recorder.messages == total), recorder.messages
    recorded = _messages(out)
    assert set(recorded) == set(source)
    for topic, messages in source.items():
        assert [raw for _, raw in recorded[topic]] == [raw for _, raw in messages], topic
    # Across topics: the recorded (receive-time) order is the bag's order of capture stamps.
    stamp_of = {raw: t for messages in source.values() for t, raw in messages}
    arrival = sorted((t, raw) for messages in recorded.values() for t, raw in messages)
    stamps = [stamp_of[raw] for _, raw in arrival]
    assert stamps == sorted(stamps)
    with BagReader(tiny_bag) as a, BagReader(out) as b:
        played, got = a.topics(), b.topics()
    for topic in source:
        (want,), (have,) = played[topic].qos, got[topic].qos
        assert (have.reliability, have.durability) == (want.reliability, want.durability), topic


@pytest.mark.parametrize(("rate", "start_s"), [(0.5, 0.0), (3.0, 0.1)])
def test_topics_rate_start_and_clock(tiny_bag, tmp_path, rate, start_s):
    source = _messages(tiny_bag)
    played = ("cam00/image_raw", "rig_calibration")
    start_ns = source["rig_calibration"][0][0] + round(start_s * 1e9)
    images = [(t, raw) for t, raw in source["cam00/image_raw"] if t >= start_ns]
    out = tmp_path / "recorded"
    with _live(out, [*source, "/clock"]) as (node, recorder):
        options = PlayOptions(
            rate=rate, start_s=start_s, topics=played, clock_hz=200, wait_for=1,
            wait_timeout_s=20,
        )  # fmt: skip
        with BagPlayer(tiny_bag, node, options) as player:
            assert player.play().unmatched == []
        # The rig calibration, latched, comes even after a --start.
        assert _wait_for(
            lambda: (
                _count(recorder, "cam00/image_raw") == len(images)
                and _count(recorder, "rig_calibration") == 1
            )
        )
    recorded = _messages(out)
    assert set(recorded) == {*played, "/clock"}
    assert [raw for _, raw in recorded["cam00/image_raw"]] == [raw for _, raw in images]
    assert [raw for _, raw in recorded["rig_calibration"]] == [source["rig_calibration"][0][1]]
    # Spacing scales with 1/rate (median of the gaps: one late wake-up does not matter).
    nominal = median(b[0] - a[0] for a, b in pairwise(images)) / rate
    live = recorded["cam00/image_raw"]
    gap = median(b[0] - a[0] for a, b in pairwise(live))
    assert 0.7 * nominal < gap < 1.6 * nominal, (gap, nominal)
    with BagReader(out) as bag:
        clock = [
            msg.clock.sec * 1_000_000_000 + msg.clock.nanosec for _, msg in bag.read(["/clock"])
        ]
    assert len(clock) >= 2
    assert clock == sorted(clock)
    assert start_ns <= clock[0]
    assert clock[-1] <= source["ground_truth"][-1][0]


def test_play_a_missing_bag_gives_one_line_and_exit_2(tmp_path, capsys):
    assert main(["play", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vgd play: error:"), err
    assert "does not exist" in err
    assert len(err.strip().splitlines()) == 1, err


def test_play_from_past_the_end_is_refused(tiny_bag, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(next_domain_id()))
    assert main(["play", str(tiny_bag), "--start", "100", "--loop", "--quiet"]) == 2
    assert "--start 100 s is past the end of the bag" in capsys.readouterr().err


def test_record_refuses_an_existing_bag(tmp_path, capsys):
    (tmp_path / "out").mkdir()
    assert main(["record", str(tmp_path / "out"), "--topics", "x"]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("topic", ["bad name", "1abc"])
def test_record_with_a_bad_topic_name_is_one_line_and_touches_no_bag(tmp_path, capsys, topic):
    out = tmp_path / "r"
    assert main(["record", str(out), "--topics", "cam00/image_raw", topic]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"--topics: {topic!r} is not a topic name (" in line
    assert not out.exists()


def test_record_with_a_bad_queue_touches_no_bag(tmp_path, capsys):
    old = tmp_path / "old"
    old.mkdir()
    (old / "metadata.yaml").write_text("kept")
    for out, extra in ((tmp_path / "new", []), (old, ["--overwrite"])):
        assert main(["record", str(out), "--topics", "x", "--queue", "0", *extra]) == 2
        assert "--queue must be >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    assert (old / "metadata.yaml").read_text() == "kept"  # --overwrite did not delete it


def _vgd(*args, env, stderr) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "vgd_ros.cli.main", *args],
        env=env, stdout=subprocess.PIPE, stderr=stderr, text=True,
    )  # fmt: skip


def test_sigint_ends_a_looping_play_and_sigterm_leaves_a_readable_bag(tiny_bag, tmp_path):
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    out = tmp_path / "recorded"
    topics = ["cam00/image_raw", "rig_calibration"]
    play_log = tmp_path / "play.err"
    record = _vgd("record", str(out), "--topics", *topics, env=env, stderr=subprocess.PIPE)
    try:
        with play_log.open("w") as log:
            play = _vgd(
                "play", str(tiny_bag), "--loop", "--topics", *topics, "--wait-for", "1",
                env=env, stderr=log,
            )  # fmt: skip
            try:
                assert _wait_for(lambda: "loop 3" in play_log.read_text(), timeout_s=60)
                play.send_signal(signal.SIGINT)
                play_out, _ = play.communicate(timeout=20)
            finally:
                play.kill()
                play.communicate()
        assert play.returncode == 0
        assert "(interrupted)" in play_out
        assert "Traceback" not in play_log.read_text()

        record.send_signal(signal.SIGTERM)
        record_out, record_err = record.communicate(timeout=20)
    finally:
        # A failed assertion must not leave the recorder running (or its pipes open).
        record.kill()
        record.communicate()
    assert record.returncode == 0, record_err
    assert "Traceback" not in record_err
    assert f"wrote {out}" in record_out
    source = {raw for _, raw in _messages(tiny_bag)["cam00/image_raw"]}
    recorded = _messages(out)
    assert len(recorded["rig_calibration"]) >= 1
    assert len(recorded["cam00/image_raw"]) >= 2 * len(source)  # two whole passes at least
    assert {raw for _, raw in recorded["cam00/image_raw"]} == source


def _counted(out) -> int:
    """Messages the recording's metadata.yaml counts so far (0 before its first chunk)."""
    try:
        info = yaml.safe_load((out / "metadata.yaml").read_text())
        return int(info["rosbag2_bagfile_information"]["message_count"])
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return 0


def test_a_killed_record_leaves_a_bag_read_up_to_its_last_chunk(tiny_bag, tmp_path):
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    out = tmp_path / "recorded"
    topics = ["cam00/image_raw", "rig_calibration"]
    record = _vgd("record", str(out), "--topics", *topics, env=env, stderr=subprocess.PIPE)
    play = _vgd(
        "play", str(tiny_bag), "--loop", "--topics", *topics, "--wait-for", "1",
        env=env, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        # A chunk is flushed every second: wait until metadata.yaml counts some, then kill.
        assert _wait_for(lambda: _counted(out) > 0, timeout_s=60)
        record.send_signal(signal.SIGKILL)
        record.communicate(timeout=20)
    finally:
        for process in (play, record):
            process.kill()
            process.communicate()
    assert record.returncode == -signal.SIGKILL
    counted = _counted(out)
    with BagReader(out) as bag:
        read = sum(t.count for t in bag.topics().values())
    assert read >= counted > 0  # every chunk metadata.yaml had counted is there
    images = [raw for _, raw in _messages(out).get("cam00/image_raw", [])]
    source = {raw for _, raw in _messages(tiny_bag)["cam00/image_raw"]}
    assert images
    assert set(images) <= source


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_background_play_stops_on_a_signal(tiny_bag, tmp_path, signum):
    """`vgd play ... --loop &` from a script: the job inherits SIGINT ignored, and still stops."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    log = tmp_path / "play.err"
    with log.open("w") as err:
        play = subprocess.Popen(
            [sys.executable, "-m", "vgd_ros.cli.main", "play", str(tiny_bag), "--loop"],
            env=env, stdout=subprocess.PIPE, stderr=err, text=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        )  # fmt: skip
        try:
            assert _wait_for(lambda: "loop 2" in log.read_text(), timeout_s=60)
            play.send_signal(signum)
            out, _ = play.communicate(timeout=20)
        finally:
            play.kill()
            play.communicate()
    assert play.returncode == 0, log.read_text()
    assert "(interrupted)" in out


def test_a_reader_that_goes_away_ends_the_command_quietly(tiny_bag):
    """`vgd info BAG | head -0`: no BrokenPipeError traceback, the exit code of SIGPIPE."""
    info = subprocess.Popen(
        [sys.executable, "-m", "vgd_ros.cli.main", "info", str(tiny_bag)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    info.stdout.close()  # before the command has written anything: it starts in ~1 s
    with info.stderr:
        err = info.stderr.read()
    assert info.wait(timeout=30) == 141
    assert err == ""


@pytest.mark.parametrize("start_s", [0.0, 0.1])
def test_progress_ends_each_pass_full_with_its_count(tiny_bag, start_s, capsys):
    from vgd_ros.cli.play import _ProgressBar

    source = _messages(tiny_bag)
    origin = min(t for messages in source.values() for t, _ in messages) + round(start_s * 1e9)
    after_start = sum(t >= origin for messages in source.values() for t, _ in messages)
    reports, bar = [], _ProgressBar()

    def report(progress) -> None:
        reports.append(progress)
        bar(progress)

    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=next_domain_id())
    node = rclpy.create_node("test_player", context=context)
    try:
        with BagPlayer(tiny_bag, node, PlayOptions(rate=20.0, start_s=start_s)) as player:
            summary = player.play(report)
    finally:
        node.destroy_node()
        context.try_shutdown()
    assert [r.pass_done for r in reports] == [False] * (len(reports) - 1) + [True]
    last = reports[-1]
    if start_s == 0:
        assert last.total == last.published == summary.messages == after_start
        count = f"{after_start}/{after_start} messages"
    else:  # the calibration, latched, is published from before the start as well
        assert last.total is None
        assert last.published == summary.messages == after_start + 1
        count = f"{after_start + 1} messages"
    final = capsys.readouterr().err.splitlines()[-1]
    assert final.endswith(f"[{'#' * 30}] {last.duration_s:6.1f}/{last.duration_s:.1f} s, {count}")


def test_play_into_a_namespace_with_ros_args(tiny_bag, tmp_path):
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    out = tmp_path / "recorded"
    record = _vgd("record", str(out), "--topics", "/rig/ground_truth", env=env,
                  stderr=subprocess.PIPE)  # fmt: skip
    try:
        play = _vgd(
            "play", str(tiny_bag), "--quiet", "--topics", "ground_truth", "--wait-for", "1",
            "--ros-args", "-r", "__ns:=/rig",
            env=env, stderr=subprocess.PIPE,
        )  # fmt: skip
        _, play_err = play.communicate(timeout=60)
        assert play.returncode == 0, play_err
        record.send_signal(signal.SIGTERM)
        _, record_err = record.communicate(timeout=20)
    finally:
        record.kill()
        record.communicate()
    assert record.returncode == 0, record_err
    # A reliable topic: the player waits for its acknowledgements, so every message is there.
    source = [raw for _, raw in _messages(tiny_bag)["ground_truth"]]
    assert [raw for _, raw in _messages(out)["/rig/ground_truth"]] == source
