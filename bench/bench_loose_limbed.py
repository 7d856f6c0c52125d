"""Benchmark of the Loose-Limbed model update, single-threaded.

Run: ``python bench/bench_loose_limbed.py``. A chain of 30 ellipsoids joined end to end (a
"snake" whose joints bend about varying axes) is fed to :class:`LooseLimbedModel`; after a
warm-up that creates the parts and connections (and lets them reach the BP thresholds), the
median per-frame update time (each frame's fastest of three runs) is printed for:

* the full update (association, Kalman, joint least squares, Gaussian BP, structure checks);
* the same sequence with ``enable_bp=False`` — the baseline the full update is compared with;
* the same ellipsoids without joints (tracking only: no connections at all);
* the motion refinement of the voxel labels (:class:`MotionLabeller`) on the chain's voxels
  (1 cm lattice points inside the ellipsoids, about 10 000 a frame, each labelled with its part
  through the association), which the model node runs after the update.

Target: full update <= 20 ms per frame for 30 parts on one core.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from vgd_ros.core.model.loose_limbed import LooseLimbedModel, LooseLimbedParams  # noqa: E402
from vgd_ros.core.model.motion_labels import MotionLabeller, part_voxels  # noqa: E402
from vgd_ros.core.types import Ellipsoid, Joint, LabelledVoxels  # noqa: E402

N_PARTS = 30
N_FRAMES = 80
WARM_UP = 20
REPEATS = 3
FRAME_NS = 33_333_333
VOXEL = 0.01


def chain_frames(seed: int = 0) -> list[tuple[list[Ellipsoid], list[Joint]]]:
    """Frames of a 30-part chain; ellipsoid order shuffled per frame."""
    rng = np.random.default_rng(seed)
    lengths = 0.1 + 0.02 * rng.random(N_PARTS)
    phases = rng.uniform(0, 2 * np.pi, (N_PARTS, 3))
    frames = []
    for t in range(N_FRAMES):
        s = t / 30.0
        r = Rotation.from_rotvec([0.0, 0.0, 0.2 * s]).as_matrix()
        tip = np.array([0.5 * s, 0.0, 1.0])
        poses, joints = [], []
        for k in range(N_PARTS):
            bend = 0.3 * np.sin(2.0 * s + phases[k])
            r = r @ Rotation.from_rotvec(bend * np.array([0.3, 0.6, 1.0]) / 1.2).as_matrix()
            center = tip + r @ np.array([lengths[k], 0.0, 0.0])
            poses.append((center, r))
            if k:
                joints.append((k - 1, k, tip.copy()))
            tip = center + r @ np.array([lengths[k], 0.0, 0.0])
        order = rng.permutation(N_PARTS)
        ids = np.empty(N_PARTS, dtype=int)
        ids[order] = np.arange(N_PARTS)
        ellipsoids = []
        for k in order:
            c, rk = poses[k]
            c = c + rng.normal(0, 0.001, 3)
            axes = (rk * np.array([lengths[k], 0.03, 0.025])).T
            ellipsoids.append(Ellipsoid(int(ids[k]), c, axes, 200, 0.1, 0))
        frame_joints = []
        for n, (a, b, p) in enumerate(joints):
            ia, ib = sorted((int(ids[a]), int(ids[b])))
            frame_joints.append(Joint(n, ia, ib, p, np.zeros(3), np.zeros(3), 8))
        frames.append((ellipsoids, frame_joints))
    return frames


def per_frame_ms(
    frames, params: LooseLimbedParams, *, with_joints: bool = True
) -> tuple[float, int, int]:
    """Median over the timed frames of each frame's fastest update in ``REPEATS`` runs, ms; and
    the final part / connection counts (the model is deterministic: every run is the same).

    The minimum over repeats filters out the other processes sharing the cores.
    """
    best = np.full(len(frames) - WARM_UP, np.inf)
    state = None
    for _ in range(REPEATS):
        model = LooseLimbedModel(params)
        for t, (ellipsoids, joints) in enumerate(frames):
            t0 = time.perf_counter()
            state = model.update((t + 1) * FRAME_NS, ellipsoids, joints if with_joints else [])
            if t >= WARM_UP:
                best[t - WARM_UP] = min(best[t - WARM_UP], time.perf_counter() - t0)
    assert state is not None
    return 1e3 * float(np.median(best)), len(state.parts), len(state.connections)


def chain_voxels(ellipsoids: list[Ellipsoid]) -> LabelledVoxels:
    """Lattice points inside the ellipsoids, each labelled with its ellipsoid's id (a point in
    two ellipsoids is kept for the first)."""
    points, labels, seen = [], [], set()
    for e in ellipsoids:
        r = int(np.ceil(e.semi_axes.max() / VOXEL))
        steps = np.arange(-r, r + 1)
        cube = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), axis=-1).reshape(-1, 3)
        ijk = cube + np.rint(np.asarray(e.center) / VOXEL).astype(int)
        local = (ijk * VOXEL - e.center) @ e.rotation / e.semi_axes
        for key in map(tuple, ijk[np.sum(local**2, axis=1) <= 1]):
            if key not in seen:
                seen.add(key)
                points.append(key)
                labels.append(e.id)
    return LabelledVoxels(0, np.array(points) * VOXEL, np.array(labels), VOXEL)


def labelling_ms(frames) -> tuple[float, int]:
    """Median per-frame :meth:`MotionLabeller.update` time (best of ``REPEATS``), ms, and the
    median voxel count; the model's states are computed once, outside the timing."""
    model = LooseLimbedModel(LooseLimbedParams())
    inputs = []
    for t, (ellipsoids, joints) in enumerate(frames):
        state = model.update((t + 1) * FRAME_NS, ellipsoids, joints)
        voxels = part_voxels(
            chain_voxels(ellipsoids), [e.id for e in ellipsoids], state.association
        )
        inputs.append((voxels, {p.id: (p.position, p.rotation) for p in state.parts}))
    best = np.full(len(frames) - WARM_UP, np.inf)
    for _ in range(REPEATS):
        labeller = MotionLabeller()
        for t, (voxels, poses) in enumerate(inputs):
            t0 = time.perf_counter()
            labeller.update(voxels.points, voxels.labels, poses, VOXEL)
            if t >= WARM_UP:
                best[t - WARM_UP] = min(best[t - WARM_UP], time.perf_counter() - t0)
    counts = [len(v.labels) for v, _ in inputs]
    return 1e3 * float(np.median(best)), int(np.median(counts))


def main() -> None:
    frames = chain_frames()
    full, n_parts, n_conn = per_frame_ms(frames, LooseLimbedParams())
    no_bp, _, _ = per_frame_ms(frames, LooseLimbedParams(enable_bp=False))
    tracking, _, _ = per_frame_ms(frames, LooseLimbedParams(), with_joints=False)
    print(f"{N_PARTS}-part chain, {N_FRAMES - WARM_UP} timed frames, best of {REPEATS}, one core")
    print(f"  final model: {n_parts} parts, {n_conn} connections")
    print(f"  full update              {full:5.2f} ms/frame   (target <= 20 ms)")
    print(f"  update, BP disabled      {no_bp:5.2f} ms/frame   full / this = {full / no_bp:5.2f}")
    ratio = full / tracking
    print(f"  tracking only, no joints {tracking:5.2f} ms/frame   full / this = {ratio:5.2f}")
    labels, voxels = labelling_ms(frames)
    print(
        f"  motion labels            {labels:5.2f} ms/frame   ({voxels} voxels; update + "
        f"labels {full + labels:5.2f} ms)"
    )


if __name__ == "__main__":
    main()
