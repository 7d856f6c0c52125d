"""Benchmark of ``vgd run``: the ingest in a process of its own against the ingest in line.

Run: ``python bench/bench_run.py [--bag BAG] [--frames N] [--rounds N]``.

It runs the offline pipeline (:func:`vgd_ros.runner.run_bag`, the default config) over one bag
both ways, alternating ``--rounds`` times, and prints each way's wall time and frames per second
(the best round; the time includes opening the bag and loading the compiled kernels, as a user
waits for them), the ratio of the two, and whether both wrote the same bytes. Without
``--bag`` it synthesizes the dancer (8 cameras, 640×480, 5 + ``--frames`` frames) first. The
ingest process pays where the machine has a second core: it reads and segments the next images
while the first fuses, decomposes, models and writes.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

from vgd_ros.config import load_config  # noqa: E402
from vgd_ros.io.bag import BagReader  # noqa: E402
from vgd_ros.io.synth_bag import write_scene_bag  # noqa: E402
from vgd_ros.runner import run_bag  # noqa: E402


def _contents(path: Path) -> list[tuple[str, int, bytes]]:
    with BagReader(path) as bag:
        return [(m.topic, m.log_time_ns, m.raw) for m in bag.messages()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, help="input bag (default: a synthesized dancer)")
    parser.add_argument("--frames", type=int, default=60, help="frames of the synthesized dancer")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    config = load_config()
    with tempfile.TemporaryDirectory(prefix="bench-run-") as tmp:
        bag = args.bag
        if bag is None:
            bag = Path(tmp) / "dancer"
            write_scene_bag("dancer", bag, frames=args.frames, background_frames=5)
        best: dict[bool, tuple[float, int]] = {}
        for _ in range(args.rounds):
            for in_process in (False, True):
                out = Path(tmp) / f"out-{in_process}"
                summary = run_bag(
                    bag, out, config, overwrite=True, progress=False, ingest_process=in_process
                )
                if in_process not in best or summary.wall_s < best[in_process][0]:
                    best[in_process] = (summary.wall_s, summary.frames)
        same = _contents(Path(tmp) / "out-False") == _contents(Path(tmp) / "out-True")
        print(f"bag {bag}, {os.cpu_count()} cores, best of {args.rounds} rounds")
        for in_process, label in ((False, "ingest in line"), (True, "ingest process")):
            wall, frames = best[in_process]
            print(f"  {label:15s} {wall:6.2f} s  {frames / wall:5.1f} frames/s")
        ratio = best[True][0] / best[False][0]
        print(f"  ratio (process / in line): {ratio:.2f}; same output: {same}")


if __name__ == "__main__":
    main()
