"""Solid part shapes of the synthetic scenes: inside tests and ray casting in the body frame.

The three shapes are those of ``vgd_msgs/GroundTruthPart`` (all lengths in metres, body frame):

* ``SHAPE_CAPSULE``: the segment ``x in [-half_length, half_length]`` on the body x axis swept by
  a sphere of radius ``radii[0]``, the whole solid then scaled along body y and z by
  ``radii[1] / radii[0]`` and ``radii[2] / radii[0]`` (an elliptic cross-section).
* ``SHAPE_SUPERQUADRIC``: Barr's superquadric with semi-axes ``radii``, exponent
  ``exponent_axial`` along x and ``exponent_section`` in the y-z cross-section:
  ``((|y/a2|^(2/e2) + |z/a3|^(2/e2))^(e2/e1) + |x/a1|^(2/e1)) <= 1``. Exponents are limited to
  (0, 2] so that the solid is convex, which makes ray casting exact (see :func:`ray_cast`).
* ``SHAPE_SPHERE``: a ball of radius ``radii[0]``.

References:
    A. H. Barr, "Superquadrics and angle-preserving transformations", IEEE CG&A 1(1), 1981.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SHAPE_CAPSULE", "SHAPE_SPHERE", "SHAPE_SUPERQUADRIC", "PartShape"]

SHAPE_CAPSULE = 0
SHAPE_SUPERQUADRIC = 1
SHAPE_SPHERE = 2

# Golden-section iterations for the superquadric ray minimum and bisection steps for its entry
# point: each shrinks the bracket to ~1e-7 of the chord (sub-micrometre for our part sizes).
_GOLDEN_STEPS = 34
_BISECT_STEPS = 26


@dataclass(frozen=True)
class PartShape:
    """The solid of one rigid part in its body frame (see the module docstring).

    Attributes:
        kind: ``SHAPE_CAPSULE``, ``SHAPE_SUPERQUADRIC`` or ``SHAPE_SPHERE``.
        half_length: capsule half segment length along body x, metres (0 for other kinds).
        radii: (3,) capsule sweep radius and y/z radii, superquadric semi-axes, or sphere radius
            (repeated), metres.
        exponent_axial, exponent_section: superquadric exponents in (0, 2] (1 for other kinds).
    """

    kind: int
    half_length: float = 0.0
    radii: np.ndarray = field(default_factory=lambda: np.ones(3))
    exponent_axial: float = 1.0
    exponent_section: float = 1.0

    def __post_init__(self) -> None:
        radii = np.asarray(self.radii, dtype=float).reshape(3)
        object.__setattr__(self, "radii", radii)
        if self.kind not in (SHAPE_CAPSULE, SHAPE_SUPERQUADRIC, SHAPE_SPHERE):
            raise ValueError(f"kind must be 0, 1 or 2, got {self.kind!r}")
        if not np.all(radii > 0) or self.half_length < 0:
            raise ValueError(f"radii {radii.tolist()} / half_length {self.half_length!r} invalid")
        for name in ("exponent_axial", "exponent_section"):
            value = getattr(self, name)
            if not 0 < value <= 2:
                raise ValueError(f"{name} must be in (0, 2] (convex), got {value!r}")

    @classmethod
    def capsule(
        cls,
        length: float,
        radius: float,
        radius_y: float | None = None,
        radius_z: float | None = None,
    ) -> PartShape:
        """A capsule whose segment is ``length`` long (total extent ``length + 2 radius``)."""
        ry = radius if radius_y is None else radius_y
        rz = radius if radius_z is None else radius_z
        return cls(SHAPE_CAPSULE, length / 2.0, np.array([radius, ry, rz]))

    @classmethod
    def superquadric(
        cls, radii: tuple[float, float, float], axial: float, section: float
    ) -> PartShape:
        """A superquadric with semi-axes ``radii`` (metres) and the two exponents."""
        return cls(SHAPE_SUPERQUADRIC, 0.0, np.asarray(radii, dtype=float), axial, section)

    @classmethod
    def sphere(cls, radius: float) -> PartShape:
        return cls(SHAPE_SPHERE, 0.0, np.full(3, float(radius)))

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) half sizes of the body-frame axis-aligned box enclosing the solid, metres."""
        if self.kind == SHAPE_CAPSULE:
            return self.radii + np.array([self.half_length, 0.0, 0.0])
        return self.radii.copy()

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Boolean (N,): whether each (N, 3) body-frame point lies in the closed solid."""
        p = np.asarray(points, dtype=float)
        if self.kind == SHAPE_SPHERE:
            return np.einsum("ij,ij->i", p, p) <= self.radii[0] ** 2
        if self.kind == SHAPE_CAPSULE:
            q = self._capsule_space(p)
            q[:, 0] -= np.clip(q[:, 0], -self.half_length, self.half_length)
            return np.einsum("ij,ij->i", q, q) <= self.radii[0] ** 2
        return self._sq_value(p) <= 1.0

    def ray_cast(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First intersection of rays with the solid, in the body frame.

        Args:
            origins: (N, 3) ray origins (outside the solid), metres.
            dirs: (N, 3) unit ray directions.

        Returns:
            ``(t, normals)``: (N,) distance along each ray to the entry point (``inf`` where the
            ray misses) and (N, 3) unit outward surface normals there (zero where it misses).
        """
        o = np.asarray(origins, dtype=float)
        d = np.asarray(dirs, dtype=float)
        t = self._sq_ray(o, d) if self.kind == SHAPE_SUPERQUADRIC else self._capsule_ray(o, d)
        hit = np.isfinite(t)
        normals = np.zeros_like(o)
        if np.any(hit):
            normals[hit] = self._normals(o[hit] + t[hit, None] * d[hit])
        return t, normals

    # --- capsule and sphere: exact quadratic solutions -------------------------------------

    def _capsule_space(self, p: np.ndarray) -> np.ndarray:
        # Scaling y, z by r/ry, r/rz maps the elliptic capsule to a round one; being affine it
        # keeps ray parameters t unchanged, so the round-capsule solution applies directly.
        return p * np.array([1.0, self.radii[0] / self.radii[1], self.radii[0] / self.radii[2]])

    def _capsule_ray(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        r = self.radii[0]
        h = self.half_length if self.kind == SHAPE_CAPSULE else 0.0
        o = self._capsule_space(o)
        d = self._capsule_space(d)
        best = np.full(len(o), np.inf)
        if h > 0:
            # Cylinder part |(y, z)| = r, accepted only where |x| <= h.
            a = d[:, 1] ** 2 + d[:, 2] ** 2
            b = o[:, 1] * d[:, 1] + o[:, 2] * d[:, 2]
            c = o[:, 1] ** 2 + o[:, 2] ** 2 - r * r
            t = _first_root(a, b, c)
            x = o[:, 0] + t * d[:, 0]
            best = np.where(np.isfinite(t) & (np.abs(x) <= h), t, best)
        for cx in (-h, h) if h > 0 else (0.0,):
            oc = o - np.array([cx, 0.0, 0.0])
            a = np.einsum("ij,ij->i", d, d)
            b = np.einsum("ij,ij->i", oc, d)
            c = np.einsum("ij,ij->i", oc, oc) - r * r
            best = np.minimum(best, _first_root(a, b, c))
        return best

    # --- superquadric: convex, so the inside function is unimodal along a ray --------------

    def _sq_value(self, p: np.ndarray) -> np.ndarray:
        a1, a2, a3 = self.radii
        e1, e2 = self.exponent_axial, self.exponent_section
        section = np.abs(p[..., 1] / a2) ** (2 / e2) + np.abs(p[..., 2] / a3) ** (2 / e2)
        return section ** (e2 / e1) + np.abs(p[..., 0] / a1) ** (2 / e1)

    def _sq_ray(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        # Clip the ray to the enclosing box (slab method), then find the minimum of the inside
        # function on that chord by golden-section search: the solid is convex, so the function
        # is quasi-convex along any line and the search is exact. If the minimum is <= 1 the
        # entry point is bracketed between the chord start and the minimum: bisect.
        ext = self.half_extents
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-ext - o) * inv
            t2 = (ext - o) * inv
        t1 = np.where(np.isnan(t1), -np.inf, t1)
        t2 = np.where(np.isnan(t2), np.inf, t2)
        near = np.max(np.minimum(t1, t2), axis=1)
        far = np.min(np.maximum(t1, t2), axis=1)
        out = np.full(len(o), np.inf)
        ok = (far > near) & (far > 0)
        if not np.any(ok):
            return out
        o, d = o[ok], d[ok]
        lo, hi = np.maximum(near[ok], 0.0), far[ok]
        g = (np.sqrt(5.0) - 1.0) / 2.0
        a, b = lo.copy(), hi.copy()
        x1, x2 = b - g * (b - a), a + g * (b - a)
        f1, f2 = self._sq_along(o, d, x1), self._sq_along(o, d, x2)
        for _ in range(_GOLDEN_STEPS):
            left = f1 < f2
            a, b = np.where(left, a, x1), np.where(left, x2, b)
            x1, x2 = np.where(left, b - g * (b - a), x2), np.where(left, x1, a + g * (b - a))
            f1, f2 = np.where(left, np.nan, f2), np.where(left, f1, np.nan)
            need1, need2 = np.isnan(f1), np.isnan(f2)
            f1[need1] = self._sq_along(o[need1], d[need1], x1[need1])
            f2[need2] = self._sq_along(o[need2], d[need2], x2[need2])
        tmin = (a + b) / 2.0
        hit = self._sq_along(o, d, tmin) <= 1.0
        t_in, t_out = lo[hit], tmin[hit]
        oh, dh = o[hit], d[hit]
        inside_start = self._sq_along(oh, dh, t_in) <= 1.0
        for _ in range(_BISECT_STEPS):
            mid = (t_in + t_out) / 2.0
            ins = self._sq_along(oh, dh, mid) <= 1.0
            t_out = np.where(ins, mid, t_out)
            t_in = np.where(ins, t_in, mid)
        entry = np.where(inside_start, lo[hit], t_out)
        idx = np.flatnonzero(ok)[hit]
        out[idx] = entry
        return out

    def _sq_along(self, o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
        return self._sq_value(o + t[:, None] * d)

    # --- normals --------------------------------------------------------------------------

    def _normals(self, p: np.ndarray) -> np.ndarray:
        if self.kind == SHAPE_SPHERE:
            n = p.copy()
        elif self.kind == SHAPE_CAPSULE:
            q = self._capsule_space(p)
            q[:, 0] -= np.clip(q[:, 0], -self.half_length, self.half_length)
            # Gradient of |q|^2 back in body coordinates (chain rule of the y/z scaling).
            n = q * np.array([1.0, self.radii[0] / self.radii[1], self.radii[0] / self.radii[2]])
        else:
            a1, a2, a3 = self.radii
            e1, e2 = self.exponent_axial, self.exponent_section
            ay, az = np.abs(p[:, 1] / a2), np.abs(p[:, 2] / a3)
            section = ay ** (2 / e2) + az ** (2 / e2)
            outer = np.where(section > 0, section, 1.0) ** (e2 / e1 - 1.0) * (2 / e1)
            n = np.stack(
                [
                    (2 / e1) * np.abs(p[:, 0] / a1) ** (2 / e1 - 1) * np.sign(p[:, 0]) / a1,
                    outer * ay ** (2 / e2 - 1) * np.sign(p[:, 1]) / a2,
                    outer * az ** (2 / e2 - 1) * np.sign(p[:, 2]) / a3,
                ],
                axis=1,
            )
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def _first_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest non-negative root of ``a t^2 + 2 b t + c = 0`` (``inf`` where none)."""
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 1e-15)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    safe_a = np.where(ok, a, 1.0)
    t0 = (-b - sq) / safe_a
    t1 = (-b + sq) / safe_a
    t = np.where(t0 >= 0, t0, t1)
    return np.where(ok & (t >= 0), t, np.inf)
