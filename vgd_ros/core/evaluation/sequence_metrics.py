"""Quality of a part model over a sequence, against ground truth (DESIGN §6, "over time").

The functions take plain arrays and ids, so they work with any tracker, not only
:class:`vgd_ros.core.model.loose_limbed.LooseLimbedModel`:

* :func:`identity_switches` — how often the model part matched to each true part changes;
* :func:`joint_centre_errors` — model joint centres vs true joints, matched one-to-one;
* :func:`holding_parts` — the model part holding most of each true part's voxels (identity
  switches on voxels);
* :func:`majority_mapping`, :func:`edge_precision_recall`, :func:`tree_edit_distance` — the model
  graph against the true kinematic tree;
* :func:`tree_edit_distance_floor` — the least distance of any model that holds only the true
  parts it has been shown (e.g. those that were the majority of some ellipsoid so far);
* :func:`joint_motion_range`, :func:`articulated_groups` — the true tree as relative motion can
  reveal it: a joint that never moves over the sequence joins its two parts into one rigid body,
  which no motion-based model (Kakadiaris & Metaxas) can, or should, tell apart.

References:
    Hubert, L., Arabie, P. (1985). Comparing partitions. Journal of Classification 2, 193–218
    (adjusted Rand index).
    Simas, G. M., de Bem, R. A., Botelho, S. S. C. (2013). 3D Representation Models Construction
    through a Volume Geometric Decomposition Method. VISAPP 2013, §7 (a quantitative metric of
    the representation model is left as future work).
    Kakadiaris, I. A., Metaxas, D. (1998). Three-dimensional human body model acquisition from
    multiple views. IJCV 30(3) (parts and joints recovered from relative motion).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

__all__ = [
    "EdgeScores",
    "JointErrors",
    "PartMapping",
    "articulated_groups",
    "edge_precision_recall",
    "holding_parts",
    "identity_switches",
    "joint_centre_errors",
    "joint_motion_range",
    "majority_mapping",
    "tree_edit_distance",
    "tree_edit_distance_floor",
]


def _majority(keys: np.ndarray, values: np.ndarray, weights: np.ndarray) -> dict[int, int]:
    """For each key, the value of largest total weight (ties → smallest value)."""
    out: dict[int, int] = {}
    if keys.size == 0:
        return out
    pairs, inverse = np.unique(np.stack([keys, values], axis=1), axis=0, return_inverse=True)
    totals = np.bincount(inverse.ravel(), weights=weights, minlength=len(pairs))
    # Pairs come sorted by (key, value); a strict > keeps the smallest value on ties.
    best: dict[int, float] = {}
    for (key, value), total in zip(pairs.tolist(), totals.tolist()):
        if key not in best or total > best[key]:
            best[key] = total
            out[key] = value
    return out


def identity_switches(
    true_ids: Sequence[ArrayLike],
    model_ids: Sequence[ArrayLike],
    *,
    weights: Sequence[ArrayLike] | None = None,
    ignore_label: int = -1,
) -> dict[int, int]:
    """Identity switches of each true part over a sequence.

    In each frame a true part is matched to the model part holding most of its ellipsoids
    (weighted, e.g. by voxel count; ties → the smallest model id). A switch is a change of that
    model id between two consecutive frames in which the true part is observed; frames where it
    is not observed are skipped.

    Args:
        true_ids: per frame, (N_t,) int true part id of each ellipsoid (e.g. the majority true
            label of its voxels); ``ignore_label`` for none. Or, for switches counted on
            voxels, the true parts of the frame's :func:`holding_parts`.
        model_ids: per frame, (N_t,) int model part id of each ellipsoid (the association), or
            the holders of :func:`holding_parts`.
        weights: per frame, (N_t,) non-negative weights; all ones if omitted.
        ignore_label: true id that is not a part.

    Returns:
        ``{true part id: number of switches}`` for every true part seen at least once.
    """
    if len(true_ids) != len(model_ids):
        raise ValueError(
            f"model_ids must have one entry per frame of true_ids ({len(true_ids)}), "
            f"got {len(model_ids)!r}"
        )
    if weights is not None and len(weights) != len(true_ids):
        raise ValueError(
            f"weights must have one entry per frame ({len(true_ids)}), got {len(weights)!r}"
        )
    last: dict[int, int] = {}
    switches: dict[int, int] = {}
    for t, (truth, model) in enumerate(zip(true_ids, model_ids)):
        truth = np.asarray(truth, dtype=np.int64).ravel()
        model = np.asarray(model, dtype=np.int64).ravel()
        w = (
            np.ones(truth.shape)
            if weights is None
            else np.asarray(weights[t], dtype=float).ravel()
        )
        if not truth.shape == model.shape == w.shape:
            raise ValueError(
                f"frame {t}: true_ids, model_ids and weights must have the same length, got "
                f"{truth.shape!r}, {model.shape!r}, {w.shape!r}"
            )
        keep = truth != ignore_label
        for part, matched in _majority(truth[keep], model[keep], w[keep]).items():
            switches.setdefault(part, 0)
            if part in last and last[part] != matched:
                switches[part] += 1
            last[part] = matched
    return dict(sorted(switches.items()))


@dataclass(frozen=True)
class JointErrors:
    """Model joint centres matched to true joints.

    Attributes:
        pairs: ``(model index, true index)`` of each match, sorted by model index.
        errors_m: (K,) distance of each match, metres.
        errors_voxels: (K,) the same in voxels.
        mean_m: mean of ``errors_m`` (NaN when nothing matched), metres.
        unmatched_model: model joints with no true joint (extra joints).
        unmatched_true: true joints with no model joint (missed joints).
    """

    pairs: tuple[tuple[int, int], ...]
    errors_m: np.ndarray
    errors_voxels: np.ndarray
    mean_m: float
    unmatched_model: int
    unmatched_true: int


def joint_centre_errors(
    model_joints: ArrayLike,
    true_joints: ArrayLike,
    *,
    voxel_size: float,
    max_distance: float = np.inf,
) -> JointErrors:
    """Match model joint centres to true joints (Hungarian, Euclidean) and measure the errors.

    Args:
        model_joints: (M, 3) model joint centres (e.g. ``ConnectionState.joint_world``), metres.
        true_joints: (T, 3) true joint centres, metres.
        voxel_size: grid resolution, metres per voxel.
        max_distance: matches farther than this are discarded (counted as unmatched), metres.

    Returns:
        The matches, their errors and the unmatched counts.
    """
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size must be a positive number, got {voxel_size!r}")
    if not max_distance > 0:
        raise ValueError(f"max_distance must be positive, got {max_distance!r}")
    model = np.asarray(model_joints, dtype=float).reshape(-1, 3)
    truth = np.asarray(true_joints, dtype=float).reshape(-1, 3)
    pairs: list[tuple[int, int]] = []
    errors: list[float] = []
    if len(model) and len(truth):
        distance = np.linalg.norm(model[:, None, :] - truth[None, :, :], axis=2)
        rows, cols = linear_sum_assignment(distance)
        for m, t in zip(rows.tolist(), cols.tolist()):
            if distance[m, t] <= max_distance:
                pairs.append((m, t))
                errors.append(float(distance[m, t]))
    errors_m = np.array(errors)
    return JointErrors(
        pairs=tuple(pairs),
        errors_m=errors_m,
        errors_voxels=errors_m / voxel_size,
        mean_m=float(errors_m.mean()) if errors else float("nan"),
        unmatched_model=len(model) - len(pairs),
        unmatched_true=len(truth) - len(pairs),
    )


def majority_mapping(
    pred_labels: ArrayLike, true_labels: ArrayLike, *, ignore_label: int = -1
) -> dict[int, int]:
    """Map each predicted part to the true part holding most of its voxels.

    Args:
        pred_labels: int array, model part id per voxel (e.g. the model's ``part_voxels``).
        true_labels: int array of the same shape, true part per voxel.
        ignore_label: label of "no part" on either side; such voxels are not counted.

    Returns:
        ``{model part id: true part id}`` (ties → the smallest true id); a model part whose
        voxels all have ``ignore_label`` as truth is absent.
    """
    return _label_majority(pred_labels, true_labels, ("pred_labels", "true_labels"), ignore_label)


def holding_parts(
    true_labels: ArrayLike, model_labels: ArrayLike, *, ignore_label: int = -1
) -> dict[int, int]:
    """Each true part's holder: the model part labelling most of its voxels.

    The inverse question of :func:`majority_mapping`; a sequence of holders gives
    :func:`identity_switches` counted on voxels instead of ellipsoids.

    Args:
        true_labels: int array, true part per voxel.
        model_labels: int array of the same shape, model part per voxel (e.g. ``part_voxels``).
        ignore_label: label of "no part" on either side; such voxels are not counted.

    Returns:
        ``{true part id: model part id}`` (ties → the smallest model id).
    """
    return _label_majority(
        true_labels, model_labels, ("true_labels", "model_labels"), ignore_label
    )


def _label_majority(
    keys: ArrayLike, values: ArrayLike, names: tuple[str, str], ignore_label: int
) -> dict[int, int]:
    """For each key label, the value label of most voxels (voxels where either is
    ``ignore_label`` left out); ``names`` name the two arrays in a shape error."""
    k = np.asarray(keys, dtype=np.int64).ravel()
    v = np.asarray(values, dtype=np.int64).ravel()
    if k.shape != v.shape:
        raise ValueError(
            f"{names[1]} must have the shape of {names[0]} {np.shape(keys)!r}, "
            f"got {np.shape(values)!r}"
        )
    keep = (k != ignore_label) & (v != ignore_label)
    return _majority(k[keep], v[keep], np.ones(int(keep.sum())))


class PartMapping:
    """The true part of each model part over a sequence, remembered while the part is unseen.

    A model may keep publishing a part that no ellipsoid of the current frame is associated
    with (held where it was last seen, for a frame or two): the frame's voxels then say
    nothing about it, and :func:`majority_mapping` alone leaves it out, so the structure
    metrics would count a correctly held part as an extra node and drop its edges. This maps
    every model part seen in a frame by that frame's majority and any other part as it was
    mapped the last frame it was seen.
    """

    def __init__(self) -> None:
        self._last: dict[int, int] = {}

    def update(
        self,
        pred_labels: ArrayLike,
        true_labels: ArrayLike,
        part_ids: Iterable[int],
        *,
        ignore_label: int = -1,
    ) -> dict[int, int]:
        """Fold in one frame; return the mapping of the frame's parts and of ``part_ids``.

        Args:
            pred_labels, true_labels, ignore_label: as for :func:`majority_mapping`.
            part_ids: the parts the model publishes this frame (seen or not).

        Returns:
            ``{model part id: true part id}``: the frame's majority mapping, plus each of
            ``part_ids`` absent from it but mapped in an earlier frame, at its last mapping.
        """
        current = majority_mapping(pred_labels, true_labels, ignore_label=ignore_label)
        self._last.update(current)
        carried = {pid: self._last[pid] for pid in part_ids if pid in self._last}
        return {**carried, **current}


@dataclass(frozen=True)
class EdgeScores:
    """Model edges against true kinematic edges.

    Attributes:
        precision: true positives / model edge keys (1.0 when the model has no edges).
        recall: true positives / true edges (1.0 when there are no true edges).
        true_positives, false_positives, false_negatives: the counts.
    """

    precision: float
    recall: float
    true_positives: int
    false_positives: int
    false_negatives: int


def _edge(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a <= b else (b, a)


def edge_precision_recall(
    model_edges: Iterable[tuple[int, int]],
    true_edges: Iterable[tuple[int, int]],
    mapping: Mapping[int, int],
) -> EdgeScores:
    """Precision and recall of the model's connections as kinematic edges.

    Each model edge ``(a, b)`` becomes the true edge ``(mapping[a], mapping[b])`` (undirected).
    Several model edges landing on the same true edge count once; a model edge with an unmapped
    end, or whose ends map to the same true part, is a false positive of its own.

    Args:
        model_edges: ``(part_a, part_b)`` of each model connection.
        true_edges: ``(part, part)`` of each true kinematic edge.
        mapping: model part id → true part id (e.g. :func:`majority_mapping`).

    Returns:
        The scores.
    """
    truth = {_edge(a, b) for a, b in true_edges}
    mapped: set[tuple[int, int]] = set()
    invalid = 0
    for a, b in model_edges:
        if a in mapping and b in mapping and mapping[a] != mapping[b]:
            mapped.add(_edge(mapping[a], mapping[b]))
        else:
            invalid += 1
    tp = len(mapped & truth)
    fp = len(mapped) - tp + invalid
    fn = len(truth) - tp
    predicted = len(mapped) + invalid
    return EdgeScores(
        precision=tp / predicted if predicted else 1.0,
        recall=tp / len(truth) if truth else 1.0,
        true_positives=tp,
        false_positives=fp,
        false_negatives=fn,
    )


def tree_edit_distance(
    model_nodes: Iterable[int],
    model_edges: Iterable[tuple[int, int]],
    true_nodes: Iterable[int],
    true_edges: Iterable[tuple[int, int]],
    mapping: Mapping[int, int],
) -> int:
    """A well-defined proxy of the edit distance from the model graph to the true tree.

    The exact tree edit distance of unordered trees is NP-hard, and the model graph need not be
    a tree. With the model parts mapped to true parts, this counts the edits of a simple,
    fixed recipe:

    * node deletions: model parts with no true part, plus, for each true part hit by ``k > 1``
      model parts, ``k - 1`` (the extra parts; merging them is one edit each);
    * node insertions: true parts hit by no model part;
    * edge edits: the size of the symmetric difference between the true edges and the mapped
      model edges (edges between two distinct mapped true parts; the others vanish with the
      node deletions above).

    It is 0 exactly when the mapping is a bijection that carries the model edges onto the true
    edges. It is not a bound on the exact distance in general (the edges of a deleted node are
    not charged): it is a structure-error count for comparing models on the same sequence.

    Args:
        model_nodes: model part ids.
        model_edges: ``(part_a, part_b)`` of each model connection.
        true_nodes: true part ids.
        true_edges: true kinematic edges.
        mapping: model part id → true part id.

    Returns:
        The number of edits.
    """
    nodes = sorted(set(model_nodes))
    truth_nodes = set(true_nodes)
    hits: dict[int, int] = {}
    deletions = 0
    for node in nodes:
        target = mapping.get(node)
        if target is None or target not in truth_nodes:
            deletions += 1
        else:
            hits[target] = hits.get(target, 0) + 1
    deletions += sum(k - 1 for k in hits.values())
    insertions = len(truth_nodes - set(hits))
    mapped = {
        _edge(mapping[a], mapping[b])
        for a, b in model_edges
        if a in mapping
        and b in mapping
        and mapping[a] != mapping[b]
        and mapping[a] in truth_nodes
        and mapping[b] in truth_nodes
    }
    truth = {_edge(a, b) for a, b in true_edges}
    return deletions + insertions + len(mapped ^ truth)


def tree_edit_distance_floor(
    true_nodes: Iterable[int], true_edges: Iterable[tuple[int, int]], reached: Iterable[int]
) -> int:
    """The least :func:`tree_edit_distance` of a model none of whose parts maps to a true part
    outside ``reached``.

    No mapped model edge can touch a true part that no model part maps to, so each such part
    costs its insertion and the insertion of every true edge it has; a model with one part per
    reached true part, carrying every true edge between them, pays exactly that.

    Args:
        true_nodes: true part ids.
        true_edges: true kinematic edges.
        reached: true part ids a model part may map to (others are ignored).

    Returns:
        The number of edits.
    """
    nodes = set(true_nodes)
    edges = {_edge(a, b) for a, b in true_edges}
    hit = nodes & set(reached)
    return len(nodes - hit) + sum(1 for a, b in edges if a not in hit or b not in hit)


# Rows of the Gram matrix of joint_motion_range computed at once (1024 × n float64).
_GRAM_ROWS = 1024


def joint_motion_range(relative_rotations: ArrayLike) -> float:
    """The range of motion of one joint over a sequence: the largest angle between any two of
    its relative rotations, radians.

    Args:
        relative_rotations: (n, 3, 3) child → parent rotations, one per frame.

    Returns:
        The largest pairwise rotation angle (0.0 for fewer than two frames).
    """
    rotations = np.asarray(relative_rotations, dtype=np.float64)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
        raise ValueError(f"relative_rotations must have shape (n, 3, 3), got {rotations.shape}")
    if len(rotations) < 2:
        return 0.0
    # trace(A^T B) of every pair is the Gram matrix of the flattened rotations; taken in row
    # blocks so that a long recording needs O(n) memory, not O(n²).
    flat = rotations.reshape(len(rotations), 9)
    smallest_trace = min(
        float((flat[start : start + _GRAM_ROWS] @ flat.T).min())
        for start in range(0, len(flat), _GRAM_ROWS)
    )
    return float(np.arccos(np.clip((smallest_trace - 1.0) / 2.0, -1.0, 1.0)))


def articulated_groups(
    parents: Mapping[int, int], motion_range: Mapping[int, float], min_range: float
) -> dict[int, int]:
    """The rigid bodies of a kinematic tree whose joints moved less than ``min_range``.

    A part whose joint with its parent moved less than ``min_range`` over the sequence moves
    rigidly with that parent, and belongs to the parent's group; groups are named by their
    topmost part.

    Args:
        parents: part id → parent id (a root is its own parent).
        motion_range: child part id → :func:`joint_motion_range` of its joint, radians; a joint
            missing here counts as articulated.
        min_range: smallest range of an articulated joint, radians (0: every joint).

    Returns:
        ``{part id: group id}`` for every part of ``parents``.
    """
    groups: dict[int, int] = {}

    def group(part: int) -> int:
        if part not in groups:
            parent = parents[part]
            rigid = parent != part and motion_range.get(part, np.inf) < min_range
            groups[part] = group(parent) if rigid else part
        return groups[part]

    for part in parents:
        group(part)
    return groups
