"""`vgd graph`: the nodes come up on the graph, and SIGTERM takes all of them down cleanly."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import next_domain_id
from rcl_interfaces.srv import GetParameters

NODES = {"camera_ingest", "occupancy_fusion", "decomposition", "loose_limbed_model"}


def _node_names(domain_id: int, wanted: set[str], timeout_s: float) -> set[str]:
    """Node names seen on the domain once ``wanted`` are all up (or at the timeout)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    probe = rclpy.create_node("graph_probe", context=context)
    try:
        deadline = time.monotonic() + timeout_s
        names: set[str] = set()
        while time.monotonic() < deadline and not wanted <= names:
            names = set(probe.get_node_names())
            time.sleep(0.1)
        return names
    finally:
        probe.destroy_node()
        context.try_shutdown()


def _children(pid: int) -> list[int]:
    return [
        int(p.name)
        for p in Path("/proc").iterdir()
        if p.name.isdigit() and (p / "stat").exists() and _parent(p) == pid
    ]


def _title(pid: int) -> str:
    """A process's command line as ps shows it (its arguments joined by spaces)."""
    return Path(f"/proc/{pid}/cmdline").read_bytes().rstrip(b"\0").replace(b"\0", b" ").decode()


def _titles(pids: list[int], timeout_s: float) -> set[str]:
    """The processes' titles, once they are the node names (or at the timeout)."""
    deadline = time.monotonic() + timeout_s
    titles = {_title(pid) for pid in pids}
    while time.monotonic() < deadline and not titles <= NODES:
        time.sleep(0.1)
        titles = {_title(pid) for pid in pids}
    return titles


def _reap(graph: subprocess.Popen) -> None:
    """Kill the graph and its node processes (sessions of their own: the graph's kill does not
    reach them, and they hold its stderr pipe open) if a test left them running."""
    children = _children(graph.pid)
    graph.kill()
    for child in children:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child, signal.SIGKILL)
    graph.communicate(timeout=10)


def _parent(proc_dir: Path) -> int | None:
    try:
        # The command name may hold spaces; the parent pid is the second field after it.
        return int((proc_dir / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


@pytest.mark.parametrize(
    ("mode", "stop"),
    [
        ([], "sigterm"),
        (["--threads", "2"], "sigterm"),
        (["--processes"], "sigterm"),
        (["--processes"], "ctrl-c"),
        (["--processes"], "sighup"),  # the terminal closed
    ],
    ids=[
        "one-process-sigterm", "two-threads-sigterm", "processes-sigterm", "processes-ctrl-c",
        "processes-sighup",
    ],
)  # fmt: skip
def test_graph_starts_every_node_and_ends_cleanly(mode: list[str], stop: str) -> None:
    processes = "--processes" in mode
    domain_id = next_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    args = [sys.executable, "-m", "vgd_ros.cli.main", "graph", *mode]
    # A session of its own, as a shell job has: Ctrl-C signals the whole process group.
    graph = subprocess.Popen(
        args, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        names = _node_names(domain_id, NODES, timeout_s=60)
        children = _children(graph.pid)
        # A node process takes its title once its node is built (warmed up), after the node
        # shows on the graph.
        titles = _titles(children, timeout_s=60) if processes else set()
        if stop == "ctrl-c":
            os.killpg(graph.pid, signal.SIGINT)
        else:
            graph.send_signal(signal.SIGHUP if stop == "sighup" else signal.SIGTERM)
        _, err = graph.communicate(timeout=30)
    finally:
        _reap(graph)
    assert names >= NODES
    assert graph.returncode == 0, err
    assert "Traceback" not in err
    assert "never retrieved" not in err
    if processes:
        assert len(children) == len(NODES)
        assert titles == NODES  # named after their node in ps and top, not `python`
        for child in children:  # every node process was stopped and reaped, none orphaned
            assert not Path(f"/proc/{child}").exists()


def _start_graph(nodes: list[str]) -> tuple[subprocess.Popen, list[int]]:
    """``vgd graph --processes --nodes ...`` on a domain of its own, once its processes exist."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    args = [sys.executable, "-m", "vgd_ros.cli.main", "graph", "--processes", "--nodes", *nodes]
    graph = subprocess.Popen(
        args, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 30
    children: list[int] = []
    while time.monotonic() < deadline and len(children) < len(nodes):
        children = _children(graph.pid)
        time.sleep(0.01)
    return graph, children


def test_graph_stopped_while_its_nodes_still_import_ends_cleanly() -> None:
    graph, children = _start_graph(sorted(NODES))
    try:
        assert len(children) == len(NODES)
        graph.send_signal(signal.SIGTERM)  # the node processes are still in their imports
        _, err = graph.communicate(timeout=40)
    finally:
        _reap(graph)
    assert graph.returncode == 0, err
    assert "Traceback" not in err
    for child in children:
        assert not Path(f"/proc/{child}").exists()


def test_node_processes_end_when_the_graph_is_killed() -> None:
    graph, children = _start_graph(sorted(NODES))
    try:
        assert len(children) == len(NODES)
        graph.kill()  # SIGKILL: the graph cannot stop them itself
        graph.communicate(timeout=10)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(_alive(c) for c in children):
            time.sleep(0.05)
        orphans = [c for c in children if _alive(c)]
    finally:
        _reap(graph)
        for child in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child, signal.SIGKILL)
    assert orphans == []


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie (an orphan's zombie waits for init)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_graph_names_a_node_that_died_and_stops_the_others() -> None:
    graph, children = _start_graph(["decomposition", "loose_limbed_model"])
    try:
        assert len(children) == 2
        (victim,) = [
            c for c in children if b".decomposition" in Path(f"/proc/{c}/cmdline").read_bytes()
        ]
        os.kill(victim, signal.SIGKILL)
        _, err = graph.communicate(timeout=40)
    finally:
        _reap(graph)
    assert graph.returncode == 1
    assert "decomposition was killed by SIGKILL; stopping the graph" in err
    assert "loose_limbed_model" not in err  # stopped on request, exit 0: nothing to report
    for child in children:
        assert not Path(f"/proc/{child}").exists()


@pytest.mark.parametrize("processes", [False, True], ids=["one-process", "processes"])
def test_ros_args_move_the_graph_into_a_namespace_and_override_parameters(
    processes, tmp_path
) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from vgd_ros.config import DEFAULT_CONFIG

    config = tmp_path / "lab.yaml"
    text = DEFAULT_CONFIG.read_text()
    assert "decomposition.max_empty_ratio: 0.3\n" in text
    config.write_text(text.replace("max_empty_ratio: 0.3\n", "max_empty_ratio: 0.25\n"))
    domain_id = next_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    args = [sys.executable, "-m", "vgd_ros.cli.main", "graph", "--nodes", "decomposition"]
    args += ["--config", str(config), *["--processes"] * processes]
    args += ["--ros-args", "-r", "__ns:=/lab", "-p", "decomposition.min_voxels:=7"]
    graph = subprocess.Popen(
        args, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    probe = rclpy.create_node("graph_probe", context=context)
    try:
        deadline = time.monotonic() + 60
        while ("decomposition", "/lab") not in probe.get_node_names_and_namespaces():
            assert time.monotonic() < deadline, "the node never appeared in /lab"
            time.sleep(0.1)
        client = probe.create_client(GetParameters, "/lab/decomposition/get_parameters")
        assert client.wait_for_service(timeout_sec=30)
        names = ["decomposition.min_voxels", "decomposition.max_empty_ratio"]
        future = client.call_async(GetParameters.Request(names=names))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        executor.spin_until_future_complete(future, timeout_sec=30)
        executor.shutdown()
        min_voxels, max_empty_ratio = future.result().values
        assert min_voxels.integer_value == 7  # the config says 10: the command line wins
        assert max_empty_ratio.double_value == 0.25  # the file reaches the node in /lab
        topics = dict(probe.get_topic_names_and_types())
        assert "/lab/ellipsoids" in topics
    finally:
        probe.destroy_node()
        context.try_shutdown()
        graph.send_signal(signal.SIGTERM)
        try:
            _, err = graph.communicate(timeout=30)
        finally:
            _reap(graph)
    assert graph.returncode == 0, err


def test_ros_args_are_refused_by_a_command_that_does_not_start_ros(capsys) -> None:
    from vgd_ros.cli.main import main

    with pytest.raises(SystemExit) as exit_info:
        main(["info", "some_bag", "--ros-args", "-r", "__ns:=/lab"])
    assert exit_info.value.code == 2
    assert "--ros-args is for the commands that start ROS" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--threads", "0"], "--threads must be >= 1, got 0"),
     (["--processes", "--threads", "2"], "--threads is for the one-process graph"),
     (["--processes", "--nodes", "decomposition", "decomposition"],
      "--nodes names 'decomposition' twice")],
)  # fmt: skip
def test_bad_graph_options_are_refused_before_any_node_starts(extra, message, capsys):
    from vgd_ros.cli.main import main

    assert main(["graph", *extra]) == 2
    assert message in capsys.readouterr().err


def test_a_log_level_in_ros_args_reaches_the_nodes_of_the_one_process_graph() -> None:
    domain_id = next_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    args = [sys.executable, "-m", "vgd_ros.cli.main", "graph", "--nodes", "decomposition"]
    args += ["--ros-args", "--log-level", "debug"]
    graph = subprocess.Popen(
        args, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        assert "decomposition" in _node_names(domain_id, {"decomposition"}, timeout_s=60)
        graph.send_signal(signal.SIGTERM)
        _, err = graph.communicate(timeout=30)
    finally:
        _reap(graph)
    assert graph.returncode == 0, err
    assert "[DEBUG]" in err  # rcl and rclpy log at debug level while the node starts
