"""The node graph: which nodes exist, and building them in one process or one each."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from rclpy.node import Node

from vgd_ros.config import DEFAULT_CONFIG
from vgd_ros.nodes.camera_ingest import CameraIngestNode
from vgd_ros.nodes.decomposition import DecompositionNode
from vgd_ros.nodes.loose_limbed_model import LooseLimbedModelNode
from vgd_ros.nodes.occupancy_fusion import OccupancyFusionNode

__all__ = ["NODE_CLASSES", "create_nodes", "spawn_node_processes"]

NODE_CLASSES: dict[str, type[Node]] = {
    "camera_ingest": CameraIngestNode,
    "occupancy_fusion": OccupancyFusionNode,
    "decomposition": DecompositionNode,
    "loose_limbed_model": LooseLimbedModelNode,
}


def _check(names: Sequence[str]) -> list[str]:
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown:
        raise ValueError(f"unknown node {unknown[0]!r} (nodes: {list(NODE_CLASSES)})")
    return list(names)


def create_nodes(
    context, *, config: Path = DEFAULT_CONFIG, names: Sequence[str] | None = None
) -> list[Node]:
    """The graph's nodes in this process, parameters from a ``--params-file``."""
    args = ["--ros-args", "--params-file", str(config)]
    return [
        NODE_CLASSES[name](context=context, cli_args=args)
        for name in _check(names or list(NODE_CLASSES))
    ]


def spawn_node_processes(
    *, config: Path = DEFAULT_CONFIG, names: Sequence[str] | None = None
) -> list[subprocess.Popen]:
    """Each node as its own process, exactly as ``ros2 run vgd_ros <node>`` would start it.

    The processes get a session of their own, so a Ctrl-C in the terminal reaches only the
    caller, which stops them once (a second SIGINT during a node's shutdown would interrupt it).
    """
    return [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                f"from vgd_ros.nodes.{name} import main; main()",
                "--ros-args",
                "--params-file",
                str(config),
            ],
            start_new_session=True,
        )
        for name in _check(names or list(NODE_CLASSES))
    ]
