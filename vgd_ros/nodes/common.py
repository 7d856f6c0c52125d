"""What every vgd_ros node shares: QoS, typed parameters, once-per-cause logging, a guard that
keeps a failing callback from ending the node, main()."""

from __future__ import annotations

import functools
import re
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
import setproctitle
from rcl_interfaces.msg import ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions

from vgd_ros.config import build_settings, check_params_files, flatten_fields
from vgd_ros.conversions.camera import time_to_ns
from vgd_ros.core.stamps import StampOrder, StampVerdict
from vgd_ros.errors import ConfigError

__all__ = [
    "LATCHED_QOS",
    "RELIABLE_QOS",
    "SENSOR_QOS",
    "GuardedNode",
    "ProblemLog",
    "SpinThread",
    "check_stamp",
    "declare_settings",
    "error_cause",
    "received_stamp",
    "run_node",
    "run_nodes",
    "stop_on_signals",
]

#: Images and other high-rate streams: keep-last 5, best effort, volatile.
SENSOR_QOS = qos_profile_sensor_data
#: Calibration and the latest model: late subscribers get the last message (as tf_static).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Results: reliable, volatile, a few frames of slack.
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

T = TypeVar("T")


def declare_settings(node: Node, cls: type[T]) -> T:
    """Declare one read-only ROS parameter per leaf field of the settings dataclass ``cls``.

    Names, defaults and descriptions come from :func:`vgd_ros.config.flatten_fields`, so a node
    and ``vgd run`` read a params file the same way. Values a params file sets are validated by
    the dataclass; a bad one raises :class:`~vgd_ros.errors.ConfigError` naming it.
    """
    values: dict[str, Any] = {}
    for name, default, doc in flatten_fields(cls):
        # A params file may write a float as a whole number (`idle_flush_s: 2`, `grid_min:
        # [-1, -1, 0]`), which rclpy would refuse for a DOUBLE parameter with a traceback; the
        # dataclass takes such values (as `vgd run` does) and rejects anything else by name.
        floats = isinstance(default, float) or (
            isinstance(default, tuple) and bool(default) and isinstance(default[0], float)
        )
        descriptor = ParameterDescriptor(
            name=name, description=doc, read_only=True, dynamic_typing=floats
        )
        if isinstance(default, tuple) and not default:
            # An empty list has no ROS type: declare the type, unset means "the default".
            value = node.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor).value
        else:
            ros_default = list(default) if isinstance(default, tuple) else default
            value = node.declare_parameter(name, ros_default, descriptor).value
        if value is not None:
            values[name] = value
    return build_settings(cls, values, node=node.get_name())


class ProblemLog:
    """Logs each cause of trouble once (then only counts it), so bad input never floods the log.

    A cause is a short key such as ``"encoding:cam03"``; :meth:`report` logs the first occurrence
    of a key at warning level and counts every occurrence.
    """

    def __init__(self, node: Node) -> None:
        self._logger = node.get_logger()
        self.counts: dict[str, int] = {}

    def report(self, cause: str, message: str) -> None:
        count = self.counts.get(cause, 0) + 1
        self.counts[cause] = count
        if count == 1:
            self._logger.warning(f"{message} (logged once; further cases are counted)")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class GuardedNode(Node):
    """A node whose subscription and timer callbacks cannot end it.

    An exception that a callback lets out would stop the executor, and with it every node it
    spins (``vgd graph`` runs them all in one). Here it is reported through the node's
    ``problems`` (a :class:`ProblemLog` the subclass creates first) once per topic, exception
    type and place in the code, with the topic and the error's text (which names the field where
    the raiser knows it), and the node goes on with the next message. The callbacks still check
    what they can and say why they refuse a message; this guard is for what they did not foresee.
    """

    def create_subscription(self, msg_type, topic: str, callback: Callable, *args, **kwargs):
        guarded = self._guard(callback, label=topic, skipped="message skipped")
        return super().create_subscription(msg_type, topic, guarded, *args, **kwargs)

    def create_timer(self, timer_period_sec: float, callback: Callable, *args, **kwargs):
        label = f"timer {getattr(callback, '__name__', 'callback')}"
        guarded = self._guard(callback, label=label, skipped="this run skipped")
        return super().create_timer(timer_period_sec, guarded, *args, **kwargs)

    def _guard(self, callback: Callable, *, label: str, skipped: str) -> Callable:
        # wraps(): rclpy reads the callback's signature to decide whether it wants MessageInfo.
        @functools.wraps(callback)
        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as err:  # any: no message may end the node
                frame = traceback.extract_tb(err.__traceback__)[-1]
                where = f"{frame.filename.rsplit('/', 1)[-1]}:{frame.lineno} in {frame.name}"
                kind = type(err).__name__
                text = " ".join(str(err).split())  # rclpy's messages span several lines
                self.problems.report(
                    f"failed:{label}:{kind}:{where}",
                    f"{label}: {kind}: {text} (at {where}): {skipped}, the node goes on",
                )

        return guarded


def error_cause(err: Exception) -> str:
    """A log cause for an error: its text with the numbers left out, so that each kind of fault
    is logged once, not each value (nor every fault of one exception class as one)."""
    return re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", str(err))


def received_stamp(problems: ProblemLog, label: str, stamp: Any) -> int | None:
    """The nanoseconds of an input's ``header.stamp``, or None for a stamp before 1970 (reported
    once per ``label``; the caller drops the message: no output can carry that stamp)."""
    ns = time_to_ns(stamp)
    if ns < 0:
        problems.report(
            f"stamp-negative:{label}",
            f"{label}: header.stamp sec {stamp.sec} nanosec {stamp.nanosec} is before 1970 "
            "(negative): message dropped",
        )
        return None
    return ns


def check_stamp(
    node: Node,
    stamps: StampOrder,
    problems: ProblemLog,
    stream: str,
    stamp_ns: int,
    *,
    label: str,
    what: str,
    skew_ns: int | None = None,
    skew_effect: str | None = None,
) -> StampVerdict:
    """Classify ``stamp_ns`` of ``stream`` and say so: a restart is logged (the caller resets its
    state), a stale stamp is reported once per stream (the caller drops the message).

    ``label`` names the source in the log (a topic), ``what`` the message kind ("image"). A
    stamp more than ``skew_ns`` (default: the restart threshold) behind the newest of another
    stream is reported once per stream, saying ``skew_effect`` (default: the messages are kept).
    """
    newest, last = stamps.newest_ns, stamps.last_ns(stream)
    verdict = stamps.classify(stream, stamp_ns)
    behind = stamps.behind_ns(stamp_ns)
    if verdict is StampVerdict.NEW and behind > (stamps.jump_ns if skew_ns is None else skew_ns):
        problems.report(
            f"stamp-skew:{stream}",
            f"{label}: header.stamp {stamp_ns} ns is {behind / 1e9:.3f} s behind the newest "
            f"stamp of another input ({stamps.newest_ns} ns): is its clock synchronized? "
            f"{skew_effect or what + 's kept'}",
        )
    if verdict is StampVerdict.RESTART:
        node.get_logger().info(
            f"{label}: header.stamp {stamp_ns} ns is before the newest {newest} ns "
            "(the source restarted): state reset"
        )
    elif verdict is StampVerdict.STALE and last is not None and stamp_ns <= last:
        problems.report(
            f"stamp:{stream}",
            f"{label}: header.stamp {stamp_ns} ns is not later than the previous {what}'s "
            f"{last} ns (duplicate or out of order): {what} dropped",
        )
    elif verdict is StampVerdict.STALE:
        problems.report(
            f"stamp-late:{stream}",
            f"{label}: header.stamp {stamp_ns} ns is from before the source restarted (newest "
            f"since then {newest} ns): {what} dropped",
        )
    return verdict


def stop_on_signals() -> threading.Event:
    """An event that SIGINT, SIGTERM and SIGHUP set (call from the main thread), so that the
    main thread, not a signal handler, stops whatever runs: a service manager's SIGTERM, a
    Ctrl-C and a closed terminal (SIGHUP) end a node or a graph the same way."""
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def _rcl_reason(err: Exception) -> str:
    """rcl's message on one line, without its source locations (``, at .../parser.c:271``)."""
    text = " ".join(str(err).split())
    return re.sub(r",? at \S+:\d+", "", text).removeprefix("failed to initialize rcl: ")


class SpinThread:
    """An executor spinning its nodes in a thread of its own until :meth:`stop`.

    The thread spins in short turns and checks its stop flag between them, and :meth:`stop`
    joins it before the executor is shut down. ``Executor.shutdown`` called under a running
    ``spin`` destroys the executor's guard condition while the spinning thread may still be
    about to trigger it (a callback taken just then): that thread then dies with
    ``InvalidHandle: cannot use Destroyable because destruction was requested``, once in a
    few hundred stops of `vgd graph`.
    """

    def __init__(self, executor: Executor, nodes: Sequence[Node] = ()) -> None:
        self.executor = executor
        for node in nodes:
            executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self) -> None:
        while not self._stop.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def start(self) -> None:
        self._thread.start()

    def is_alive(self) -> bool:
        """False once the thread has ended by itself (a callback raised) or was stopped."""
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread after its current turn, then shut the executor down (its nodes stay
        for the caller to destroy)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout_s)
        self.executor.shutdown(timeout_sec=timeout_s)


def run_node(factory: Callable[..., Node], args: Sequence[str] | None = None) -> int:
    """``main()`` of a node executable: one node, spun until SIGINT or SIGTERM.

    The process takes the node's name (after any ``__node:=`` remap) as its title, so that
    ps, top and htop tell a graph's processes apart (they were all ``python``).
    """

    def create(context: Context) -> list[Node]:
        node = factory(context=context)
        setproctitle.setproctitle(node.get_name())
        return [node]

    return run_nodes(create, args)


def run_nodes(
    factory: Callable[[Context], list[Node]],
    args: Sequence[str] | None = None,
    *,
    threads: int = 1,
) -> int:
    """Init rclpy, build the nodes, spin them until SIGINT or SIGTERM, then stop them in order.

    ``threads`` > 1 shares the nodes out among that many executor threads (one per node at most).

    rclpy's own signal handlers are not used: they shut the context down under running callbacks
    and raise KeyboardInterrupt wherever the main thread happens to be, half-way through a
    constructor or ``destroy_node`` included. Here a signal only sets a flag; the main thread
    then stops the executor, destroys the nodes and shuts rclpy down. Returns 1 when the
    executor ended by itself (a callback raised), 2 when a parameter value is bad (one line on
    stderr names it), else 0.
    """
    stop = stop_on_signals()
    # `vgd graph --processes` starts its nodes with SIGINT blocked so that a stop sent during
    # the imports waits for the handler above; a pending one lands here.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    context = Context()
    argv = list(sys.argv if args is None else args)
    try:
        # A bad params file: one line naming it, as for a bad value below.
        check_params_files(argv)
        rclpy.init(args=argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except (ConfigError, RCLError) as err:
        print(f"error: {_rcl_reason(err)}", file=sys.stderr)
        return 2
    nodes: list[Node] = []
    spinners: list[SpinThread] = []
    try:
        if not stop.is_set():
            try:
                nodes = factory(context)
            except ConfigError as err:
                # A bad parameter value: one line naming it, as `vgd run` gives, no traceback.
                print(f"error: {err}", file=sys.stderr)
                return 2
        # One thread by default: the callbacks are Python and hold the interpreter lock anyway.
        # More threads share the nodes out, one single-threaded executor each: rclpy's
        # multi-threaded executor handed callbacks over slowly enough that the graph fell behind
        # 8 cameras at 10 Hz (0.67x the input rate, 11 of 40 sets lost) where one thread keeps
        # up (1.03x, none lost; bench/bench_live_graph.py), and a node's callbacks run one at a
        # time in either (one mutually exclusive group per node).
        count = max(1, min(threads, len(nodes)))
        spinners = [
            SpinThread(SingleThreadedExecutor(context=context), nodes[i::count])
            for i in range(count)
        ]
        for spinner in spinners:
            spinner.start()
        while not stop.wait(0.2) and all(s.is_alive() for s in spinners):
            pass
    finally:
        for spinner in spinners:
            spinner.stop()
        for node in nodes:
            diagnostics = getattr(node, "diagnostics", None)
            if diagnostics is not None:  # the counters of its /diagnostics, since the start
                print(diagnostics.summary(), file=sys.stderr, flush=True)
            node.destroy_node()
        context.try_shutdown()
    return 0 if stop.is_set() else 1
