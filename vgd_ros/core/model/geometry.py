"""Rotation, shape and Gaussian message-passing helpers of the Loose-Limbed model.

Pose perturbations are *left* (world-frame) perturbations: a 6-vector ``x = (dc, dθ)`` moves a
pose ``(c, R)`` to ``(c + dc, exp(dθ) R)``. This is the parameterization of every 6×6
covariance in :mod:`vgd_ros.core.model.loose_limbed` (x, y, z in metres, rotation vector about the
world x, y, z in radians).

References:
    Sudderth, E. B., Ihler, A. T., Freeman, W. T., Willsky, A. S. (2003). Nonparametric Belief
    Propagation. CVPR 2003 (message-passing structure; Gaussian BP is its parametric case).
    Sigal, L., Isard, M., Sigelman, B. H., Black, M. J. (2003). Attractive people: Assembling
    loose-limbed models using non-parametric belief propagation. NIPS 2003.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "chordal_mean",
    "combined_shape",
    "exp_so3",
    "gaussian_bp",
    "log_so3",
    "log_so3_batch",
    "resolve_axes",
    "skew",
]


def _proper_signed_permutations() -> tuple[np.ndarray, np.ndarray]:
    """(24, 3) axis indices and (24, 3) signs of the signed permutations with determinant +1."""
    perms, signs = [], []
    for perm in itertools.permutations(range(3)):
        parity = np.linalg.det(np.eye(3)[:, list(perm)])
        for sign in itertools.product((1.0, -1.0), repeat=3):
            if parity * np.prod(sign) > 0:
                perms.append(perm)
                signs.append(sign)
    return np.array(perms, dtype=np.intp), np.array(signs)


# Column i of the resolved rotation is SIGNS[m, i] * observed[:, PERMS[m, i]]; every candidate
# keeps a right-handed frame because parity(perm) * prod(signs) = +1.
_PERMS, _SIGNS = _proper_signed_permutations()
_IDENTITY_PERM = np.arange(3)


def skew(v: np.ndarray) -> np.ndarray:
    """(3, 3) matrix ``[v]×`` with ``[v]× w = v × w`` for a (3,) vector ``v``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_so3(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the (3,) rotation vector ``w`` (radians), Rodrigues' formula."""
    theta = float(np.linalg.norm(w))
    k = skew(w)
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)


def log_so3(rotation: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (radians, norm <= π) of a (3, 3) rotation matrix."""
    return log_so3_batch(rotation[None])[0]


# Above this angle the antisymmetric part loses precision (sin θ → 0): scipy's quaternion path.
_NEAR_PI = np.pi - 1e-3


def log_so3_batch(rotations: np.ndarray) -> np.ndarray:
    """(K, 3) rotation vectors of (K, 3, 3) rotation matrices.

    Closed form θ / (2 sin θ) · vee(R - R^T); it is an order of magnitude cheaper than a
    scipy ``Rotation`` round trip, which only the rare angles near π still take.
    """
    vee = np.stack(
        [
            rotations[:, 2, 1] - rotations[:, 1, 2],
            rotations[:, 0, 2] - rotations[:, 2, 0],
            rotations[:, 1, 0] - rotations[:, 0, 1],
        ],
        axis=1,
    )
    cos = np.clip((np.trace(rotations, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    small = theta < 1e-6
    scale = np.where(small, 0.5, theta / (2.0 * np.sin(np.where(small, 1.0, theta))))
    out = vee * scale[:, None]
    near_pi = theta > _NEAR_PI
    if np.any(near_pi):
        out[near_pi] = Rotation.from_matrix(rotations[near_pi]).as_rotvec()
    return out


def chordal_mean(rotations: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted chordal L2 mean of (K, 3, 3) rotations: the rotation nearest Σ w_k R_k."""
    total = np.einsum("k,kij->ij", weights, rotations)
    u, _, vt = np.linalg.svd(total)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def resolve_axes(
    rotation: np.ndarray,
    semi_axes: np.ndarray,
    reference: np.ndarray,
    *,
    swap_tolerance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Choose the signs and order of an ellipsoid's axes closest to a reference orientation.

    The decomposition gives each axis up to its sign, and axes of nearly equal length may come
    in either order. Among the 24 right-handed signed permutations of the observed axes, those
    that only exchange axes whose lengths differ by at most ``swap_tolerance`` (relative) are
    candidates; the one with the smallest rotation angle to ``reference`` wins.

    Args:
        rotation: (3, 3) observed rotation, columns = unit axes, longest first.
        semi_axes: (3,) observed semi-axis lengths, metres, in the same order.
        reference: (3, 3) predicted rotation (columns = the body axes to match).
        swap_tolerance: largest relative length difference of two axes that may be swapped.

    Returns:
        ``(rotation, semi_axes)`` reordered and re-signed: (3, 3) and (3,).
    """
    lengths = semi_axes[_PERMS]
    own = semi_axes[None, :]
    rel = np.abs(lengths - own) / np.maximum(np.maximum(lengths, own), 1e-12)
    allowed = np.all((_PERMS == _IDENTITY_PERM) | (rel <= swap_tolerance), axis=1)
    # trace(reference^T R_candidate) = Σ_i s_i (reference[:, i] · rotation[:, perm_i]).
    gram = reference.T @ rotation
    score = np.sum(_SIGNS * gram[np.arange(3), _PERMS], axis=1)
    score = np.where(allowed, score, -np.inf)
    best = int(np.argmax(score))
    return rotation[:, _PERMS[best]] * _SIGNS[best], semi_axes[_PERMS[best]]


def combined_shape(
    centers: np.ndarray,
    rotations: np.ndarray,
    semi_axes: np.ndarray,
    reference: np.ndarray,
    *,
    swap_tolerance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moment ellipsoid of a union of solid ellipsoids.

    Each solid ellipsoid weighs its volume and has second moment ``R diag(a²/5) R^T`` about its
    centre; the union's moments follow from the parallel-axis theorem, and the equivalent
    solid ellipsoid has semi-axes ``sqrt(5 λ)`` along the eigenvectors.

    Args:
        centers: (K, 3) centres, metres.
        rotations: (K, 3, 3) rotations (columns = axes).
        semi_axes: (K, 3) semi-axis lengths, metres.
        reference: (3, 3) rotation the result's axes are resolved against.
        swap_tolerance: see :func:`resolve_axes`.

    Returns:
        ``(center (3,), rotation (3, 3), semi_axes (3,))`` of the union.
    """
    weights = np.prod(semi_axes, axis=1)
    weights = weights / weights.sum()
    center = weights @ centers
    offsets = centers - center
    local = np.einsum("kij,kj,klj->kil", rotations, semi_axes**2 / 5.0, rotations)
    moment = np.einsum("k,kij->ij", weights, local + offsets[:, :, None] * offsets[:, None, :])
    eigval, eigvec = np.linalg.eigh(moment)
    order = np.argsort(-eigval, kind="stable")
    axes = eigvec[:, order]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    lengths = np.sqrt(5.0 * np.maximum(eigval[order], 0.0))
    rotation, lengths = resolve_axes(axes, lengths, reference, swap_tolerance=swap_tolerance)
    return center, rotation, lengths


def gaussian_bp(
    node_information: np.ndarray,
    edges: np.ndarray,
    factor_information: np.ndarray,
    factor_vector: np.ndarray,
    *,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian belief propagation over pairwise factors, in information form.

    Node ``i`` has the local potential ``N⁻¹(h=0, J_i)`` on its 6-D pose perturbation; factor
    ``e`` between ``edges[e] = (a, b)`` has the potential ``exp(-x^T Λ x / 2 + η^T x)`` on the
    stacked ``x = (x_a, x_b)``. Messages are passed in parallel (flooding schedule); on a tree
    they are exact after as many iterations as its diameter, on a loopy graph this is loopy
    Gaussian BP, whose means are exact at convergence.

    Args:
        node_information: (N, 6, 6) information matrices of the local potentials.
        edges: (E, 2) node indices of the factors.
        factor_information: (E, 12, 12) ``Λ`` of each factor.
        factor_vector: (E, 12) ``η`` of each factor.
        iterations: number of message-passing sweeps.

    Returns:
        ``(J_in, h_in)``: (N, 6, 6) and (N, 6), the product of the messages arriving at each
        node (to be combined with the node's own potential).
    """
    n_nodes = node_information.shape[0]
    n_edges = edges.shape[0]
    j_in = np.zeros((n_nodes, 6, 6))
    h_in = np.zeros((n_nodes, 6))
    if n_edges == 0:
        return j_in, h_in
    # Directed messages: d < E goes a→b of edge d, d >= E goes b→a of edge d - E.
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    lam = factor_information
    eta = factor_vector
    own_j = np.concatenate([lam[:, :6, :6], lam[:, 6:, 6:]])
    cross = np.concatenate([lam[:, 6:, :6], lam[:, :6, 6:]])  # Λ_dst,src
    other_j = np.concatenate([lam[:, 6:, 6:], lam[:, :6, :6]])
    own_h = np.concatenate([eta[:, :6], eta[:, 6:]])
    other_h = np.concatenate([eta[:, 6:], eta[:, :6]])
    reverse = np.concatenate([np.arange(n_edges) + n_edges, np.arange(n_edges)])
    msg_j = np.zeros((2 * n_edges, 6, 6))
    msg_h = np.zeros((2 * n_edges, 6))
    for _ in range(iterations):
        j_in = np.zeros((n_nodes, 6, 6))
        h_in = np.zeros((n_nodes, 6))
        np.add.at(j_in, dst, msg_j)
        np.add.at(h_in, dst, msg_h)
        # Everything the source knows except what the destination told it.
        j_src = node_information[src] + j_in[src] - msg_j[reverse] + own_j
        h_src = h_in[src] - msg_h[reverse] + own_h
        # Marginalize the source out of the factor × source belief.
        solved_j = np.linalg.solve(j_src, np.transpose(cross, (0, 2, 1)))
        solved_h = np.linalg.solve(j_src, h_src[:, :, None])[:, :, 0]
        msg_j = other_j - cross @ solved_j
        msg_j = 0.5 * (msg_j + np.transpose(msg_j, (0, 2, 1)))
        msg_h = other_h - np.einsum("dij,dj->di", cross, solved_h)
    j_in = np.zeros((n_nodes, 6, 6))
    h_in = np.zeros((n_nodes, 6))
    np.add.at(j_in, dst, msg_j)
    np.add.at(h_in, dst, msg_h)
    return j_in, h_in
