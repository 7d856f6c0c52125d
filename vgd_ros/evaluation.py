"""``vgd eval``: quality of a run against the synthetic ground truth, per frame and over time.

Works on the output of ``vgd run`` (occupancy, ellipsoids, ground truth), or on an input bag, which
is run in memory first. The decomposition is re-run on each recorded grid with the same settings
(it is deterministic): that gives the voxel labels that the messages do not carry, checks that the
recorded ellipsoids are reproduced, and times it. The Loose-Limbed model is re-run the same way
for the part associations the sequence metrics need.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vgd_ros.config import PipelineConfig
from vgd_ros.conversions.grid import occupancy_from_msg
from vgd_ros.conversions.ground_truth import ground_truth_from_msg
from vgd_ros.core.decomposition.labels import ellipsoid_voxels
from vgd_ros.core.decomposition.vgd import decompose
from vgd_ros.core.evaluation import metrics, sequence_metrics
from vgd_ros.core.evaluation.part_content import FrameContent, part_content
from vgd_ros.core.model.loose_limbed import LooseLimbedModel
from vgd_ros.core.model.state import ModelState
from vgd_ros.core.synthetic.labels import ground_truth_labels
from vgd_ros.core.synthetic.skeleton import GroundTruthFrame
from vgd_ros.core.types import DecompositionResult
from vgd_ros.errors import BagError
from vgd_ros.io.bag import BagReader
from vgd_ros.runner import run_bag

__all__ = ["DEFAULT_MIN_ARTICULATION_DEG", "Evaluation", "ellipsoid_report", "evaluate"]

# A joint that moves less than this over a sequence is scored as rigid in the articulated tree:
# the model's rigid merge needs 0.15 rad (8.6°) of motion, and the synthetic scenes' joints move
# either 0° or at least 10° (the dancer's ankles).
DEFAULT_MIN_ARTICULATION_DEG = 5.0


@dataclass(frozen=True)
class Evaluation:
    """Per-frame rows, the summary that ``vgd eval --json`` prints, and the per-ellipsoid
    report of every evaluated frame with ground truth (:func:`ellipsoid_report`)."""

    rows: list[dict]
    summary: dict
    ellipsoid_reports: list[dict] = dataclasses.field(default_factory=list)


def _mean(values) -> float | None:
    finite = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.mean(finite)) if finite else None


def _majority_truth(labels: np.ndarray, truth: np.ndarray, n: int) -> np.ndarray:
    """True part id holding most voxels of each ellipsoid (-1 if none; ties → smallest id)."""
    out = np.full(n, -1, dtype=np.int64)
    mask = (labels >= 0) & (truth >= 0)
    for ellipsoid, part in sequence_metrics.majority_mapping(labels[mask], truth[mask]).items():
        out[ellipsoid] = part
    return out


def _nearest_truth(stamps: list[int]) -> Callable[[int], int | None]:
    """The ground-truth stamp of a frame: ``frame stamp → ground-truth stamp`` (None: none).

    Ground truth is stamped at the nominal capture instant of each frame, a frame at the latest
    of its set's camera stamps, which jitter moves off the nominal instant (by up to a quarter
    period in ``vgd synth``). So a frame takes the nearest ground truth within half a frame
    period (the median gap between ground-truth stamps): a neighbouring frame's ground truth is
    at least that far, so the match is that capture's or none. With fewer than two ground-truth
    messages the period is unknown and only an equal stamp matches.
    """
    gaps = np.diff(stamps)
    tolerance = int(np.median(gaps)) // 2 if len(gaps) else 0

    def nearest(stamp: int) -> int | None:
        i = bisect.bisect_left(stamps, stamp)
        near = [s for s in stamps[max(i - 1, 0) : i + 1] if abs(s - stamp) <= tolerance]
        return min(near, key=lambda s: abs(s - stamp)) if near else None

    return nearest


def evaluate(
    path: str | Path,
    config: PipelineConfig,
    *,
    baselines: bool = True,
    every: int = 1,
    min_articulation_deg: float = DEFAULT_MIN_ARTICULATION_DEG,
) -> Evaluation:
    """Metrics of every ``every``-th frame of a run output (or of an input bag, run first).

    ``min_articulation_deg``: a true joint whose range of motion over the sequence stays below
    this is scored as rigid in the articulated tree (``tree_edit_distance_articulated``).
    """
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    if not (math.isfinite(min_articulation_deg) and min_articulation_deg >= 0):
        raise ValueError(
            f"min_articulation_deg must be finite and >= 0, got {min_articulation_deg!r}"
        )
    path = Path(path)
    with BagReader(path) as bag:
        topics = bag.topics()
    if "occupancy" not in topics:
        if "rig_calibration" not in topics:
            raise BagError(f"bag {str(path)!r} has neither run outputs nor camera input")
        with tempfile.TemporaryDirectory() as tmp:
            run_bag(path, Path(tmp) / "run", config, progress=False)
            return evaluate(
                Path(tmp) / "run",
                config,
                baselines=baselines,
                every=every,
                min_articulation_deg=min_articulation_deg,
            )
    return _evaluate_output(
        path, config, baselines=baselines, every=every, min_articulation=min_articulation_deg
    )


@dataclass(frozen=True)
class _Articulation:
    """The true tree over a sequence and its articulated tree (every joint that moved less
    than the threshold contracted: its two parts are one rigid body).

    Attributes:
        names: true part id → name.
        edges: true kinematic edges ``(parent, child)``.
        groups: true part id → its body (the id of the body's topmost part).
        range_deg: child part id → range of motion of its joint, degrees.
    """

    names: dict[int, str]
    edges: list[tuple[int, int]]
    groups: dict[int, int]
    range_deg: dict[int, float]

    @classmethod
    def of_sequence(cls, truth_msgs, min_range_deg: float) -> _Articulation:
        """From every ground-truth frame of the sequence (background-only frames have none)."""
        relative: dict[int, list[np.ndarray]] = {}
        parents: dict[int, int] = {}
        names: dict[int, str] = {}
        for msg in truth_msgs:
            gt = ground_truth_from_msg(msg)
            by_id = {p.id: p for p in gt.parts}
            for p in gt.parts:
                parents[p.id], names[p.id] = p.parent_id, p.name
                if p.parent_id != p.id:
                    parent = by_id[p.parent_id]
                    relative.setdefault(p.id, []).append(parent.rotation.T @ p.rotation)
        ranges = {
            pid: sequence_metrics.joint_motion_range(np.array(rotations))
            for pid, rotations in relative.items()
        }
        groups = sequence_metrics.articulated_groups(parents, ranges, math.radians(min_range_deg))
        edges = sorted((parent, child) for child, parent in parents.items() if parent != child)
        return cls(names, edges, groups, {pid: math.degrees(r) for pid, r in ranges.items()})

    def body_of(self) -> np.ndarray:
        """Lookup array: true part id → body id (ids absent from the sequence map to
        themselves)."""
        lookup = np.arange(max(self.groups, default=-1) + 1)
        lookup[list(self.groups)] = list(self.groups.values())
        return lookup


def _evaluate_output(
    path: Path, config: PipelineConfig, *, baselines: bool, every: int, min_articulation: float
) -> Evaluation:
    params = config.decomposition.decomposition
    model = LooseLimbedModel(config.model.model)
    rows: list[dict] = []
    reproduced = True
    seq_true, seq_model, seq_weights = [], [], []
    # Per frame, each true part and the model part holding most of its voxels (part_voxels).
    voxel_true, voxel_model = [], []
    ari_frame, ari_model = [], []
    # The same against the articulated truth: parts that never move apart as one body.
    ari_frame_bodies, ari_model_bodies = [], []
    last_state = last_mapping = last_articulated = last_gt = None
    # Published trees: how often the edge set changes; the articulated distance per frame.
    tree_changes, last_edges = 0, None
    articulated_ted: list[tuple[int, int]] = []
    part_mapping = sequence_metrics.PartMapping()
    # The same, against the true parts joined into the rigid bodies their motion shows.
    articulated_mapping = sequence_metrics.PartMapping()
    # True parts (and bodies) that were the majority of an ellipsoid in some evaluated frame
    # so far: a model whose every part, in each frame it is seen, is one ellipsoid can map to no
    # other (tree_edit_distance_floor).
    reached: set[int] = set()
    reached_bodies: set[int] = set()
    reports: list[dict] = []
    with BagReader(path) as bag:
        truth_by_stamp = {m.log_time_ns: msg for m, msg in bag.read(["ground_truth"])}
        truth_of = _nearest_truth(sorted(truth_by_stamp))
        articulation = _Articulation.of_sequence(truth_by_stamp.values(), min_articulation)
        body_of = articulation.body_of()
        recorded = {m.log_time_ns: len(msg.ellipsoids) for m, msg in bag.read(["ellipsoids"])}
        for index, (message, grid_msg) in enumerate(bag.read(["occupancy"])):
            grid = occupancy_from_msg(grid_msg)
            start = time.perf_counter()
            result = decompose(grid, params)
            ms = (time.perf_counter() - start) * 1e3
            reproduced &= recorded.get(message.log_time_ns) == len(result.ellipsoids)
            voxels = ellipsoid_voxels(result, grid)
            state = _confirmed(model.update(result.stamp_ns, result.ellipsoids, voxels))
            parts = state.part_voxels
            edges = frozenset((c.part_a, c.part_b) for c in state.connections)
            tree_changes += last_edges is not None and edges != last_edges
            last_edges = edges
            if index % every:
                continue
            truth_stamp = truth_of(grid.stamp_ns)
            gt_msg = truth_by_stamp[truth_stamp] if truth_stamp is not None else None
            gt = ground_truth_from_msg(gt_msg) if gt_msg is not None else None
            truth = ground_truth_labels(gt, grid.geometry) if gt is not None else None
            true_joints = (
                np.array([j[2] for j in gt.joints]).reshape(-1, 3) if gt is not None else None
            )
            fm = metrics.frame_metrics(result, grid, truth, true_joints)
            row = {"stamp_ns": grid.stamp_ns, "ms": ms, **fm.to_dict()}
            if not grid.occupied.any():
                # Nothing to cover or to cut: no score (an empty grid's 1.0 would read as a
                # perfect frame, and a run of empty grids as a perfect run).
                row["coverage"] = None
                if row.get("segmentation"):
                    row["segmentation"]["ari"] = None
            if truth is not None:
                n = len(result.ellipsoids)
                content = part_content(
                    result.labels,
                    truth,
                    grid.occupied,
                    n,
                    [(parent, child) for parent, child, _ in gt.joints],
                )
                row["bridging"] = content.n_bridging
                row["bridging_branches"] = content.n_bridging_branches
                row["true_parts"] = content.n_true_parts
                row["count_ratio"] = content.count_ratio
                reports.append(ellipsoid_report(grid.stamp_ns, result, content, gt))
                seq_true.append(_majority_truth(result.labels, truth, n))
                reached.update(seq_true[-1][seq_true[-1] >= 0].tolist())
                # Bodies by their own majority: two parts of one body together may outweigh a
                # third part that is the ellipsoid's majority among parts.
                body_truth = np.where(truth >= 0, body_of[np.maximum(truth, 0)], -1)
                bodies = _majority_truth(result.labels, body_truth, n)
                reached_bodies.update(bodies[bodies >= 0].tolist())
                seq_model.append(np.asarray(state.association, dtype=np.int64))
                seq_weights.append(np.array([e.n_voxels for e in result.ellipsoids], float))
                occupied = grid.occupied & (truth >= 0)
                if occupied.any():  # a frame without a true voxel in the grid is not scored
                    ari_frame.append(
                        metrics.adjusted_rand_index(truth[occupied], result.labels[occupied])
                    )
                    ari_frame_bodies.append(
                        metrics.adjusted_rand_index(body_truth[occupied], result.labels[occupied])
                    )
                # The model's labels: every occupied voxel's part, as the model explains it.
                # In the voxels' order: the occupied ones, x fastest (voxel_points). They score
                # the model's ARI and map its parts to true parts for the structure metrics.
                voxel_truth = truth.ravel(order="F")[grid.occupied.ravel(order="F")]
                known = voxel_truth >= 0
                known_truth, known_parts = voxel_truth[known], parts.labels[known]
                if known.any():
                    ari_model.append(metrics.adjusted_rand_index(known_truth, known_parts))
                    ari_model_bodies.append(
                        metrics.adjusted_rand_index(body_of[known_truth], known_parts)
                    )
                holder = sequence_metrics.holding_parts(known_truth, known_parts)
                voxel_true.append(np.fromiter(holder.keys(), np.int64, len(holder)))
                voxel_model.append(np.fromiter(holder.values(), np.int64, len(holder)))
                last_mapping = part_mapping.update(
                    known_parts, known_truth, [p.id for p in state.parts]
                )
                last_articulated = articulated_mapping.update(
                    known_parts, body_of[known_truth], [p.id for p in state.parts]
                )
                last_state, last_gt = state, gt
                articulated_ted.append(
                    (
                        grid.stamp_ns,
                        _articulated_distance(state, last_articulated, articulation),
                    )
                )
                if baselines and n > 0:
                    for name, fn in (
                        ("kmeans", metrics.kmeans_baseline),
                        ("gmm", metrics.gmm_baseline),
                    ):
                        base = fn(grid, n)
                        scores = metrics.segmentation_scores(base.labels, truth, occupied)
                        row[name] = {"ari": scores.ari, "ms": base.elapsed_ms}
            rows.append(row)
    summary = _summarize(rows, reproduced)
    if seq_true:
        switches = sequence_metrics.identity_switches(seq_true, seq_model, weights=seq_weights)
        by_voxels = sequence_metrics.identity_switches(voxel_true, voxel_model)
        summary["model"] = {
            "identity_switches": int(sum(switches.values())),
            "identity_switches_voxels": int(sum(by_voxels.values())),
            "ari_refined": _mean(ari_model),
            "ari_per_frame": _mean(ari_frame),
            "ari_refined_articulated": _mean(ari_model_bodies),
            "ari_per_frame_articulated": _mean(ari_frame_bodies),
            **_structure_scores(
                last_state, last_mapping, last_gt, grid.geometry.resolution, reached
            ),
            **_articulated_scores(last_state, last_articulated, articulation, reached_bodies),
            **_settled_distance(articulated_ted),
            "tree_changes": int(tree_changes),
        }
    return Evaluation(rows, summary, reports)


def ellipsoid_report(
    stamp_ns: int, result: DecompositionResult, content: FrameContent, gt: GroundTruthFrame
) -> dict:
    """JSON-ready report of one frame: each ellipsoid's voxels, geometry and true parts.

    Shares are rounded to 3 decimals, metres to millimetres: the report is for reading the
    failure cases, and a sequence of them stays small.
    """
    names = {p.id: p.name for p in gt.parts}
    ellipsoids = []
    for e, c in zip(result.ellipsoids, content.ellipsoids):
        ellipsoids.append(
            {
                "id": e.id,
                "n_voxels": c.n_voxels,
                "empty_ratio": round(float(e.empty_ratio), 3),
                "center_m": [round(float(v), 3) for v in e.center],
                "semi_axes_m": [round(float(v), 3) for v in e.semi_axes],
                "outside_share": round(c.outside_share, 3),
                "parts": [
                    {
                        "part": s.part,
                        "name": names[s.part],
                        "n_voxels": s.n_voxels,
                        "share": round(s.share, 3),
                        "of_part": round(s.of_part, 3),
                    }
                    for s in c.parts
                ],
                "bridges": [
                    [names[a], names[b], "branches" if (a, b) in c.across_branches else "chain"]
                    for a, b in c.bridges
                ],
            }
        )
    return {
        "stamp_ns": int(stamp_ns),
        "true_parts": content.n_true_parts,
        "bridging": content.n_bridging,
        "bridging_branches": content.n_bridging_branches,
        "count_ratio": None if math.isnan(content.count_ratio) else round(content.count_ratio, 3),
        "ellipsoids": ellipsoids,
    }


def _structure_scores(
    state, mapping: dict[int, int], gt, voxel_size: float, reached: set[int]
) -> dict:
    """Joint-centre error, edge precision/recall and tree-edit distance at the last frame, and
    the floor of that distance for a model that maps to the ``reached`` true parts only.

    ``mapping``: model part → true part (:class:`sequence_metrics.PartMapping`).
    """
    model_edges = [(c.part_a, c.part_b) for c in state.connections]
    true_edges = [(parent, child) for parent, child, _ in gt.joints]
    edges = sequence_metrics.edge_precision_recall(model_edges, true_edges, mapping)
    joints = sequence_metrics.joint_centre_errors(
        np.array([c.joint_world for c in state.connections]).reshape(-1, 3),
        np.array([j[2] for j in gt.joints]).reshape(-1, 3),
        voxel_size=voxel_size,
        max_distance=4 * voxel_size,
    )
    true_nodes = [p.id for p in gt.parts]
    ted = sequence_metrics.tree_edit_distance(
        [p.id for p in state.parts], model_edges, true_nodes, true_edges, mapping
    )
    floor = sequence_metrics.tree_edit_distance_floor(true_nodes, true_edges, reached)
    return {
        "parts": len(state.parts),
        "connections": len(state.connections),
        "edge_precision": edges.precision,
        "edge_recall": edges.recall,
        "joint_centre_error_voxels": _mean(list(joints.errors_voxels)),
        "tree_edit_distance": int(ted),
        "tree_edit_distance_floor": int(floor),
    }


def _confirmed(state: ModelState) -> ModelState:
    """The state a tracker follows: its confirmed parts (tentative ones may still vanish)."""
    return dataclasses.replace(state, parts=tuple(p for p in state.parts if not p.tentative))


#: The articulated tree-edit distance is averaged from this far into the sequence on (the parts
#: need motion to be revealed; the issue's target counts from 2 s of motion).
SETTLED_S = 2.0


def _settled_distance(per_frame: list[tuple[int, int]]) -> dict:
    """Mean articulated tree-edit distance over the frames from ``SETTLED_S`` on, or over the
    second half of a shorter sequence (``from_s`` says which)."""
    if not per_frame:
        return {}
    start = per_frame[0][0]
    late = [d for stamp, d in per_frame if stamp - start >= SETTLED_S * 1e9]
    from_s = SETTLED_S
    if not late:
        half = per_frame[len(per_frame) // 2 :]
        late = [d for _, d in half]
        from_s = (half[0][0] - start) * 1e-9
    return {
        "tree_edit_distance_articulated_mean": float(np.mean(late)),
        "tree_edit_distance_articulated_mean_from_s": round(from_s, 2),
    }


def _articulated_distance(state, mapping: dict[int, int], articulation: _Articulation) -> int:
    """Tree-edit distance of a frame's model to the articulated tree."""
    groups = articulation.groups
    bodies = sorted(set(groups.values()))
    edges = [(groups[a], groups[b]) for a, b in articulation.edges if groups[a] != groups[b]]
    return int(
        sequence_metrics.tree_edit_distance(
            [p.id for p in state.parts],
            [(c.part_a, c.part_b) for c in state.connections],
            bodies,
            edges,
            mapping,
        )
    )


def _articulated_scores(
    state, mapping: dict[int, int], articulation: _Articulation, reached_bodies: set[int]
) -> dict:
    """Tree-edit distance at the last frame to the articulated tree, and its floor for a model
    of the ``reached_bodies`` only."""
    groups = articulation.groups
    bodies = sorted(set(groups.values()))
    edges = [(groups[a], groups[b]) for a, b in articulation.edges if groups[a] != groups[b]]
    ted = _articulated_distance(state, mapping, articulation)
    return {
        "articulated_bodies": len(bodies),
        "rigid_joints": {
            articulation.names[child]: round(articulation.range_deg[child], 1)
            for child in sorted(groups)
            if groups[child] != child
        },
        "tree_edit_distance_articulated": int(ted),
        "tree_edit_distance_articulated_floor": sequence_metrics.tree_edit_distance_floor(
            bodies, edges, reached_bodies
        ),
    }


def _summarize(rows: list[dict], reproduced: bool) -> dict:
    def col(key, sub=None):
        return [(r.get(key) or {}).get(sub) if sub else r.get(key) for r in rows]

    def seg(key):
        return [(r.get("segmentation") or {}).get(key) for r in rows]

    def joint(key):
        return [(r.get("joints") or {}).get(key) for r in rows]

    return {
        "frames": len(rows),
        "reproduced": reproduced,
        "coverage": _mean(col("coverage")),
        "union_iou": _mean(col("union_iou")),
        "mean_empty_ratio": _mean(col("mean_empty_ratio")),
        "max_empty_ratio": max((v for v in col("max_empty_ratio") if v is not None), default=None),
        "ellipsoids": _mean(col("n_ellipsoids")),
        "true_parts": _mean(col("true_parts")),
        "count_ratio": _mean(col("count_ratio")),
        "bridging_per_frame": _mean(col("bridging")),
        "max_bridging": max((v for v in col("bridging") if v is not None), default=None),
        "bridging_branches_per_frame": _mean(col("bridging_branches")),
        "ari": _mean(seg("ari")),
        "matched_part_iou": _mean(seg("matched_part_iou")),
        "over_segmentation": _mean(seg("over_segmentation")),
        "under_segmentation": _mean(seg("under_segmentation")),
        "joint_precision": _mean(joint("precision")),
        "joint_recall": _mean(joint("recall")),
        "joint_error_voxels": _mean(joint("mean_error")),
        "ms_per_frame": _mean(col("ms")),
        "baselines": {
            name: {"ari": _mean(col(name, "ari")), "ms_per_frame": _mean(col(name, "ms"))}
            for name in ("kmeans", "gmm")
        },
    }
