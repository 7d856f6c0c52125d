"""Benchmark of the live node graph fed by ``vgd play``, next to ``vgd run`` on the same bag.

Run: ``python bench/bench_live_graph.py [--processes | --threads N] [--frames N] [--fps HZ]
[--bag BAG]``.

It synthesizes the default scene (``dancer``, 8 cameras, 640×480, 5 background frames + N
frames at ``--fps``, 10 Hz by default) unless ``--bag`` is given, starts the graph — ``vgd graph``
(every node in one process, one executor thread) or, with ``--processes``, one process per
node as :func:`vgd_ros.graph.spawn_node_processes` starts them — on a ROS domain of its own, and
plays the bag into it with ``vgd play`` twice: a warm-up pass (compiled kernels, look-up tables),
then the measured pass. It prints:

* input rate (image sets per second) and output rate (models per second), and their ratio;
* dropped sets: frames with the objects in view that gave no model;
* capture-to-model latency p50 / p99. A set's start is the wall time the last message of the set
  in the bag — the last camera's ``camera_info``, published right after its image — arrived at
  a probe subscriber in this process, i.e. when the set was out plus one (small) transport; its
  end is the arrival of the ``loose_limbed_model`` with the same stamp. (The header stamp is the
  bag's capture time, not a wall time, so it cannot be the start.)
* CPU per process during the measured pass (user + system, from /proc), as a share of one core;
* offline ``vgd run`` frames per second on the same bag, in the same run.

Targets (issue 6): keeps up live with 8 cameras at 10 Hz at 64³; offline >= 10 frames/s at 64³.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import struct  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
SHM_2MB = "SHM?max_msg_size=2MB&sockets_size=16MB"


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def header_stamp_ns(cdr: bytes) -> int:
    """The header stamp of a raw CDR message whose first field is a std_msgs/Header."""
    sec, nanosec = struct.unpack_from("<iI", cdr, 4)  # after the 4-byte encapsulation header
    return sec * 1_000_000_000 + nanosec


class Probe:
    """Arrival wall times, by header stamp, of the sets' last messages and of the models."""

    def __init__(self, last_topic: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo
        from vgd_msgs.msg import LooseLimbedModel

        from vgd_ros.nodes.common import LATCHED_QOS, SENSOR_QOS, SpinThread

        self.sets: dict[int, float] = {}
        self.models: dict[int, float] = {}
        self.node = rclpy.create_node("bench_probe")
        # Raw: the probe only reads the stamp.
        self.node.create_subscription(
            CameraInfo, last_topic, lambda m: self._arrived(self.sets, m), SENSOR_QOS, raw=True
        )
        self.node.create_subscription(
            LooseLimbedModel,
            "loose_limbed_model",
            lambda m: self._arrived(self.models, m),
            LATCHED_QOS,
            raw=True,
        )
        self._spinner = SpinThread(SingleThreadedExecutor(), [self.node])
        self._spinner.start()

    @staticmethod
    def _arrived(store: dict[int, float], data: bytes) -> None:
        store.setdefault(header_stamp_ns(data), time.monotonic())

    def clear(self) -> None:
        self.sets.clear()
        self.models.clear()

    def close(self) -> None:
        self._spinner.stop()
        self.node.destroy_node()


def vgd(*args: str) -> list[str]:
    return [sys.executable, "-m", "vgd_ros.cli.main", *args]


def play(bag: Path, wait_topics: list[str], limit_s: float = 300.0) -> tuple[float, float]:
    """``vgd play`` the bag once; its wall seconds and CPU seconds (from wait4's rusage)."""
    proc = subprocess.Popen(
        vgd("play", str(bag), "--quiet", "--wait-for", "1", "--wait-topics", *wait_topics),
        stdout=subprocess.DEVNULL,
    )
    t0 = time.monotonic()
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - t0 > limit_s:
            proc.kill()
            _, status, usage = os.wait4(proc.pid, 0)
            break
        time.sleep(0.05)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"vgd play failed with exit code {proc.returncode}")
    return time.monotonic() - t0, usage.ru_utime + usage.ru_stime


def settle(probe: Probe, expected: int, quiet_s: float = 10.0, limit_s: float = 180.0) -> None:
    """Wait until every expected model came out, or none came for ``quiet_s``."""
    deadline = time.monotonic() + limit_s
    last_count, last_change = -1, time.monotonic()
    while time.monotonic() < deadline:
        count = len(probe.models)
        if count >= expected:
            return
        if count != last_count:
            last_count, last_change = count, time.monotonic()
        elif time.monotonic() - last_change > quiet_s:
            return
        time.sleep(0.05)


def rate(times: list[float]) -> float:
    times = sorted(times)
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=None, help="bag to play (default: synthesize)")
    parser.add_argument("--frames", type=int, default=40, help="frames with the dancer in view")
    parser.add_argument("--fps", type=float, default=10.0, help="capture rate of the bag, Hz")
    parser.add_argument("--cameras", type=int, default=8, help="cameras of the synthesized bag")
    parser.add_argument("--processes", action="store_true", help="one process per node")
    parser.add_argument("--threads", type=int, default=1, help="executor threads (one process)")
    parser.add_argument("--domain-id", type=int, default=87, help="ROS domain of the run")
    args = parser.parse_args()
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    # Fast DDS's default transport (UDP, 64 KiB fragments) drops parts of best-effort
    # megabyte images between processes; shared memory with 2 MB messages carries them.
    # (LARGE_DATA does too, but its TCP teardown can deadlock a process at exit in this
    # Fast DDS 3.2.) Every process of the run inherits this; set it to DEFAULT to compare.
    transport = os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", SHM_2MB)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from vgd_ros.config import load_config
    from vgd_ros.conversions.camera import rig_from_msg
    from vgd_ros.graph import NODE_CLASSES, spawn_node_processes
    from vgd_ros.io.bag import BagReader
    from vgd_ros.io.synth_bag import write_scene_bag
    from vgd_ros.runner import run_bag

    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag
        if bag is None:
            bag = Path(tmp) / "dancer"
            t0 = time.perf_counter()
            write_scene_bag("dancer", bag, cameras=args.cameras, frames=args.frames, fps=args.fps)
            print(f"synthesized {bag.name}: {args.cameras} cameras, 5 + {args.frames} frames at "
                  f"{args.fps:g} Hz, 640x480, in {time.perf_counter() - t0:.1f} s")  # fmt: skip
        with BagReader(bag) as reader:
            calibration = next(msg for _, msg in reader.read(["rig_calibration"]))
            rig, _, background_until = rig_from_msg(calibration)
            stamps = sorted(
                {m.log_time_ns for m in reader.messages([f"{rig.cameras[0].name}/image_raw"])}
            )
        object_frames = [s for s in stamps if s >= background_until]
        if stamps[-1] - stamps[0] < 3_000_000_000:
            # Each node restarts on a stamp jumping back by more than a second from the last it
            # saw. A graph that drops the first sets of the measured pass shows the model a
            # smaller jump than the bag's length: a short bag's pass would be taken for late
            # frames and dropped whole.
            raise SystemExit("the bag must last at least 3 s (more --frames)")
        images = [f"{cam.name}/image_raw" for cam in rig.cameras]
        grid = load_config().fusion.geometry()

        if args.processes:
            graph = spawn_node_processes()
            names = list(NODE_CLASSES)
        else:
            graph = [subprocess.Popen(vgd("graph", "--threads", str(args.threads)))]
            names = ["graph (all nodes)"]
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: clean up below
        probe = Probe(f"{rig.cameras[-1].name}/camera_info")
        try:
            # The probe's topic too: nothing else subscribes to it, and a set published before
            # the probe has matched the new player would have no start time.
            wait_topics = [*images, "rig_calibration", f"{rig.cameras[-1].name}/camera_info"]
            play(bag, wait_topics)  # warm-up: kernels compiled, look-up tables built
            settle(probe, len(object_frames))
            probe.clear()
            cpu_before = [cpu_seconds(p.pid) for p in graph]
            t0 = time.monotonic()
            play_wall, play_cpu = play(bag, wait_topics)
            settle(probe, len(object_frames))
            cpu = [cpu_seconds(p.pid) - c for p, c in zip(graph, cpu_before)]
            # CPU shares over the time the graph had work: until the last model came out.
            wall = max([t0 + play_wall, *probe.models.values()]) - t0
        finally:
            # The graph goes first, and is killed if it does not end: with LARGE_DATA, Fast DDS
            # can deadlock tearing down a participant whose TCP peer is still alive (seen
            # here in a node busy with its backlog, and then in the probe waiting on it).
            for proc in graph:
                proc.terminate()
            for proc in graph:
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    print(f"pid {proc.pid} ignored SIGTERM for 15 s; killed", file=sys.stderr)
                    proc.kill()
                    proc.wait()
            probe.close()
            rclpy.try_shutdown()

        sets = {s: t for s, t in probe.sets.items() if s >= background_until}
        models = {s: t for s, t in probe.models.items() if s >= background_until}
        latency_ms = 1e3 * np.array([models[s] - sets[s] for s in models if s in sets])
        in_rate, out_rate = rate(list(sets.values())), rate(list(models.values()))
        mode = (
            "one process per node"
            if args.processes
            else f"one process, {args.threads} executor thread(s)"
        )
        shape = "x".join(map(str, grid.shape))
        print(f"live graph ({mode}), {len(rig.cameras)} cameras at {args.fps:g} Hz, "
              f"grid {shape}, Fast DDS transport {transport}:")  # fmt: skip
        print(f"  input  {in_rate:5.2f} sets/s ({len(sets)} of {len(object_frames)} sets seen "
              f"by the probe)")  # fmt: skip
        ratio = f" = {out_rate / in_rate:.2f} x input" if in_rate else ""
        print(f"  output {out_rate:5.2f} models/s{ratio}")
        print(f"  dropped sets: {len(object_frames) - len(models)} of {len(object_frames)}")
        if len(latency_ms):
            print(f"  capture-to-model latency: p50 {np.percentile(latency_ms, 50):.0f} ms, "
                  f"p99 {np.percentile(latency_ms, 99):.0f} ms")  # fmt: skip
        for name, seconds in zip(names, cpu):
            print(f"  CPU {name:<20} {100 * seconds / wall:5.0f} % of a core")
        print(f"  CPU {'vgd play':<20} {100 * play_cpu / play_wall:5.0f} % of a core")

        summary = run_bag(bag, Path(tmp) / "offline", load_config(), progress=False)
        print(f"offline vgd run, same bag: {summary.frames_per_second:.2f} frames/s "
              f"({summary.frames} frames in {summary.wall_s:.1f} s); live output rate / offline "
              f"= {out_rate / max(summary.frames_per_second, 1e-9):.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
