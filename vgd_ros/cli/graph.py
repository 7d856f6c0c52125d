"""``vgd graph``: start the node graph, in one process or one process per node."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

from vgd_ros.config import DEFAULT_CONFIG, load_config
from vgd_ros.errors import ConfigError
from vgd_ros.graph import NODE_CLASSES, create_nodes, named_twice, spawn_node_processes
from vgd_ros.nodes.common import run_nodes, stop_on_signals

#: How long a node process may take to stop before it is killed.
SHUTDOWN_TIMEOUT_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="params file")
    parser.add_argument(
        "--nodes", nargs="+", choices=list(NODE_CLASSES), default=list(NODE_CLASSES),
        help="nodes to start (default: all)",
    )  # fmt: skip
    parser.add_argument("--processes", action="store_true", help="one process per node")
    parser.add_argument(
        "--threads", type=int, default=1, metavar="N",
        help="executor threads of the one-process graph, the nodes shared out among them "
        "(default 1: the callbacks hold the interpreter lock anyway; docs/performance.md)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    load_config(args.config)  # a bad file fails here with one line, before any node starts
    twice = named_twice(args.nodes)
    if twice:
        raise ConfigError(f"--nodes names {twice[0]!r} twice")
    if args.threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {args.threads}")
    if args.processes and args.threads != 1:
        raise ConfigError("--threads is for the one-process graph; --processes runs one per node")
    if args.processes:
        return _run_processes(args)
    # Ctrl-C and SIGTERM (a service manager, `kill`) end the graph the same way in both modes:
    # the main thread only waits for the signal, then stops the nodes in order.
    return run_nodes(
        lambda context: create_nodes(
            context, config=args.config, names=args.nodes, ros_args=args.ros_args
        ),
        # Also global: rcl reads the log level (and --enclave etc.) from the context's arguments.
        args=args.ros_args,
        threads=args.threads,
    )


def _run_processes(args: argparse.Namespace) -> int:
    stop = stop_on_signals()
    procs = dict(
        zip(
            args.nodes,
            spawn_node_processes(config=args.config, names=args.nodes, ros_args=args.ros_args),
        )
    )
    dead: dict[str, int] = {}
    while not stop.wait(0.2):
        dead = {name: proc.returncode for name, proc in procs.items() if proc.poll() is not None}
        if dead:  # a node died: take the rest down rather than run a broken graph
            for name, code in dead.items():
                print(f"vgd graph: {name} {_describe_exit(code)}; stopping the graph",
                      file=sys.stderr)  # fmt: skip
            break
    failed = bool(dead)
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for name, proc in procs.items():
        try:
            code = proc.wait(timeout=SHUTDOWN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()  # hung in its shutdown: do not hang the whole graph with it
            proc.wait()
            print(f"vgd graph: {name} did not stop within {SHUTDOWN_TIMEOUT_S:g} s: killed",
                  file=sys.stderr)  # fmt: skip
            failed = True
            continue
        if code != 0 and name not in dead:
            print(f"vgd graph: {name} {_describe_exit(code)}", file=sys.stderr)
        failed = failed or code != 0
    return 1 if failed else 0


def _describe_exit(code: int) -> str:
    if code == 0:
        return "exited by itself"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"
