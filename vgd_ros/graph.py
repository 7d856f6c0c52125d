"""The node graph: which nodes exist, and building them in one process or one each."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from rclpy.node import Node

from vgd_ros.config import DEFAULT_CONFIG
from vgd_ros.nodes.camera_ingest import CameraIngestNode
from vgd_ros.nodes.decomposition import DecompositionNode
from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode
from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

__all__ = ["NODE_CLASSES", "create_nodes", "named_twice", "spawn_node_processes"]

# prctl option: the signal a process gets when its parent dies (linux/prctl.h); the function
# looked up once here, not in a forked child.
_PR_SET_PDEATHSIG = 1
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform == "linux" else None

NODE_CLASSES: dict[str, type[Node]] = {
    "camera_ingest": CameraIngestNode,
    "occupancy_fusion": OccupancyFusionNode,
    "decomposition": DecompositionNode,
    "loose_limbed_model": LooseLimbedModelNode,
}


def named_twice(names: Sequence[str]) -> list[str]:
    """The node names that ``names`` lists more than once, sorted."""
    return sorted({n for n in names if list(names).count(n) > 1})


def _check(names: Sequence[str]) -> list[str]:
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown:
        raise ValueError(f"unknown node {unknown[0]!r} (nodes: {list(NODE_CLASSES)})")
    twice = named_twice(names)
    if twice:
        # Two nodes of one name would share every topic and parameter: never what is meant.
        raise ValueError(f"node {twice[0]!r} is named twice")
    return list(names)


def create_nodes(
    context,
    *,
    config: Path = DEFAULT_CONFIG,
    names: Sequence[str] | None = None,
    ros_args: Sequence[str] = (),
) -> list[Node]:
    """The graph's nodes in this process, parameters from a ``--params-file``.

    ``ros_args`` (``--ros-args ...``: remaps, a namespace, ``-p`` overrides) follow the params
    file on each node's command line, so they override it.
    """
    args = ["--ros-args", "--params-file", str(config), *ros_args]
    return [
        NODE_CLASSES[name](context=context, cli_args=args)
        for name in _check(names or list(NODE_CLASSES))
    ]


def spawn_node_processes(
    *,
    config: Path = DEFAULT_CONFIG,
    names: Sequence[str] | None = None,
    ros_args: Sequence[str] = (),
) -> list[subprocess.Popen]:
    """Each node as its own process, exactly as ``ros2 run vgd_ros <node>`` would start it.

    ``ros_args`` follow the params file on each command line, as in :func:`create_nodes`.

    The processes get a session of their own, so a Ctrl-C in the terminal reaches only the
    caller, which stops each of them once; on Linux each also gets SIGTERM if the caller dies
    without stopping them. They start with SIGINT blocked and unblock it once
    their handler is in place (``run_nodes``): a stop sent while a node is still importing
    would otherwise end it with a traceback.
    """
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return _spawn(config, _check(names or list(NODE_CLASSES)), ros_args)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _spawn(config: Path, names: list[str], ros_args: Sequence[str]) -> list[subprocess.Popen]:
    return [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                f"from vgd_ros.nodes.{name} import main; raise SystemExit(main())",
                "--ros-args",
                "--params-file",
                str(config),
                *ros_args,
            ],
            start_new_session=True,
            preexec_fn=_end_with(os.getpid()) if _PRCTL is not None else None,
        )
        for name in names
    ]


def _end_with(parent: int) -> Callable[[], None]:
    """For the child, before exec: SIGTERM when ``parent`` dies, however it dies (SIGKILL
    included), so no node outlives the graph that started it (PR_SET_PDEATHSIG). Only calls
    what was looked up before the fork (no dlopen in the child)."""

    def hook() -> None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # the parent died before the call took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return hook
