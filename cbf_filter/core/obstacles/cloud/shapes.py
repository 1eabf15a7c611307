"""Convex primitives in their local frame, evaluated for many points or rays at once.

One :class:`Shape` is a sphere, box, cylinder, capsule, ellipsoid or convex
polytope (a hull: its half-spaces ``A x ≤ b``), with the same conventions as
coal (boxes by half-sides, cylinders and capsules along local z by their
half-length). Everything here is plain numpy over (N, 3) arrays, no loop over
points, so the self-filter, the distance bounds and the ray caster run on a
whole cloud per call.

* :meth:`Shape.sdf` — signed distance of each point (negative inside). Exact
  for every kind but the polytope and the ellipsoid, where it is the largest
  plane value / a scaled-sphere value: exact inside and on the faces, a lower
  bound off a polytope's edges, an approximation for the ellipsoid.
* :meth:`Shape.ray` — the entry distance ``t ≥ 0`` of each ray ``o + t d``
  (``inf`` on a miss); a ray starting inside gets 0.
* :meth:`Shape.sphere_cover` — spheres whose union contains the shape, for
  the KD-tree distance bound.
* :meth:`Shape.scaled_padded` — MoveIt's ``scale`` and ``padding`` as a new
  shape of the same kind (see :mod:`.selffilter` for which set is removed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

KINDS = ("sphere", "box", "cylinder", "capsule", "ellipsoid", "convex")


class ShapeError(ValueError):
    """A geometry this module cannot represent (one line naming it)."""


@dataclass(frozen=True)
class Shape:
    """A convex primitive in its local frame.

    ``size``: sphere (r,), box (hx, hy, hz) half-sides, cylinder / capsule
    (r, half-length), ellipsoid (a, b, c) semi-axes, convex: unused (the
    vertices ``V`` (K, 3) and the planes ``A`` (F, 3) unit normals, ``b`` (F,)
    describe it)."""

    kind: str
    size: np.ndarray
    V: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    b: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ShapeError(f"shape kind '{self.kind}': must be one of {', '.join(KINDS)}")

    # ------------------------------------------------------------ builders
    @classmethod
    def convex(cls, vertices: np.ndarray) -> "Shape":
        """The convex hull of ``vertices`` (K, 3) as half-spaces (scipy qhull)."""
        from scipy.spatial import ConvexHull

        V = np.asarray(vertices, dtype=float).reshape(-1, 3)
        try:
            hull = ConvexHull(V)
        except Exception as exc:  # qhull raises its own error types
            raise ShapeError(f"convex hull of {len(V)} vertices failed: "
                             f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        eq = hull.equations  # rows [n, c] with n·x + c ≤ 0 inside, n unit
        return cls("convex", np.zeros(0), V[hull.vertices], eq[:, :3].copy(), -eq[:, 3].copy())

    def bounding_radius(self) -> float:
        """Radius of a sphere about the local origin that contains the shape."""
        k, s = self.kind, self.size
        if k == "sphere":
            return float(s[0])
        if k == "box":
            return float(np.linalg.norm(s))
        if k == "cylinder":
            return math.hypot(s[0], s[1])
        if k == "capsule":
            return float(s[0] + s[1])
        if k == "ellipsoid":
            return float(np.max(s))
        return float(np.max(np.linalg.norm(self.V, axis=1)))

    def scaled_padded(self, scale: float, padding: float) -> "Shape":
        """MoveIt's ``scaleAndPadd``: every dimension times ``scale`` plus
        ``padding`` (a box's half-sides, a radius, a half-length; a polytope's
        planes move out by ``padding`` after scaling about the origin)."""
        if not (scale > 0 and padding >= 0):
            raise ShapeError(f"scale {scale} must be > 0 and padding {padding} >= 0")
        if self.kind == "convex":
            V = self.V * scale
            return Shape("convex", self.size, V, self.A.copy(), self.b * scale + padding)
        return Shape(self.kind, self.size * scale + padding)

    # ------------------------------------------------------------ distance
    def sdf(self, P: np.ndarray) -> np.ndarray:
        """Signed distance (N,) of local points ``P`` (N, 3) to the shape."""
        k, s = self.kind, self.size
        if k == "sphere":
            return np.linalg.norm(P, axis=1) - s[0]
        if k == "box":
            return _box_sdf(P, s)
        if k == "cylinder":
            rho = np.hypot(P[:, 0], P[:, 1])
            return _rect_sdf(rho - s[0], np.abs(P[:, 2]) - s[1])
        if k == "capsule":
            z = np.clip(P[:, 2], -s[1], s[1])
            return np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + (P[:, 2] - z) ** 2) - s[0]
        if k == "ellipsoid":
            # |P/a| − 1 scaled by the smallest semi-axis: exact for a sphere
            return (np.linalg.norm(P / s, axis=1) - 1.0) * float(np.min(s))
        return np.max(P @ self.A.T - self.b, axis=1)

    # ---------------------------------------------------------------- rays
    def ray(self, O: np.ndarray, D: np.ndarray) -> np.ndarray:
        """Entry distance (N,) of unit rays ``O + t D`` (local frame); inf on a miss.
        ``O`` may be (1, 3): one origin for all rays (a camera)."""
        k, s = self.kind, self.size
        if k == "sphere":
            return _ray_sphere(O, D, s[0])
        if k == "ellipsoid":
            Os, Ds = O / s, D / s
            n = np.linalg.norm(Ds, axis=1)
            return _ray_sphere(Os, Ds / n[:, None], 1.0) / n
        if k == "box":
            lo, hi = _slabs(O, D, -s, s)
            return _entry(lo, hi)
        if k == "cylinder":
            lo_c, hi_c = _ray_infinite_cylinder(O, D, s[0])
            lo_z, hi_z = _slabs(O[:, 2:], D[:, 2:], -s[1:2], s[1:2])
            return _entry(np.maximum(lo_c, lo_z), np.minimum(hi_c, hi_z))
        if k == "capsule":
            lo_c, hi_c = _ray_infinite_cylinder(O, D, s[0])
            lo_z, hi_z = _slabs(O[:, 2:], D[:, 2:], -s[1:2], s[1:2])
            t = _entry(np.maximum(lo_c, lo_z), np.minimum(hi_c, hi_z))
            for zc in (-s[1], s[1]):
                t = np.minimum(t, _ray_sphere(O - np.array([0.0, 0.0, zc]), D, s[0]))
            return t
        return _ray_polytope(O, D, self.A, self.b)

    # --------------------------------------------------------------- cover
    def sphere_cover(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres (S, 3) and radii (S,) of spheres whose union contains the shape.

        The shape's bounding box is cut into cells of at most ``spacing`` per
        side; each cell's part of the shape lies in the cell, so a sphere
        about the cell centre through its corners covers it. Cells the shape
        does not reach (centre farther than the half-diagonal) are dropped. A
        cylinder or capsule is cut along its axis only (each slab's disc is
        covered by one sphere on the axis: radius ``√(r² + (s/2)²)``), a
        polytope into slabs along its principal axis (see
        :func:`_polytope_slab_cover`)."""
        if not spacing > 0:
            raise ShapeError(f"sphere cover spacing {spacing} must be > 0")
        k, s = self.kind, self.size
        if k == "sphere":
            return np.zeros((1, 3)), np.array([s[0]])
        if k in ("cylinder", "capsule"):
            m = max(1, math.ceil(2 * s[1] / spacing))
            h = s[1] / m
            z = -s[1] + h * (2 * np.arange(m) + 1)
            C = np.column_stack([np.zeros(m), np.zeros(m), z])
            R = np.full(m, math.hypot(s[0], h) if k == "cylinder" else s[0] + h)
            return C, R
        if k == "convex":
            return _polytope_slab_cover(self.V, spacing)
        m = np.maximum(1, np.ceil(2 * s / spacing)).astype(int)
        step = 2 * s / m
        axes = [-s[i] + step[i] * (np.arange(m[i]) + 0.5) for i in range(3)]
        C = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        half = 0.5 * float(np.linalg.norm(step))
        return C, np.full(len(C), half)


# ------------------------------------------------------------------ helpers
def _polytope_slab_cover(V: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering the hull of ``V``, one per slab of at most ``spacing``
    along the principal axis (largest spread of the vertices).

    The hull's part inside a slab ``a ≤ u·x ≤ b`` is the convex hull of the
    vertices inside it and of the points where hull edges cross the planes
    ``u·x = a`` and ``u·x = b``; a sphere containing those points contains
    that part (a ball is convex). Centre: their bounding box's middle."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(V)
    tri = hull.simplices
    E = np.unique(np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1),
                  axis=0)
    c0 = V.mean(axis=0)
    u = np.linalg.svd(V - c0, full_matrices=False)[2][0]
    z = (V - c0) @ u
    lo, hi = float(z.min()), float(z.max())
    m = max(1, math.ceil((hi - lo) / spacing))
    cuts = np.linspace(lo, hi, m + 1)
    za, zb = z[E[:, 0]], z[E[:, 1]]
    C, R = [], []
    for a, b in zip(cuts[:-1], cuts[1:]):
        parts = [V[(z >= a) & (z <= b)]]
        for plane in (a, b):
            cross = (za - plane) * (zb - plane) < 0
            if cross.any():
                w = ((plane - za[cross]) / (zb[cross] - za[cross]))[:, None]
                parts.append(V[E[cross, 0]] + w * (V[E[cross, 1]] - V[E[cross, 0]]))
        P = np.vstack(parts)
        centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
        C.append(centre)
        R.append(float(np.linalg.norm(P - centre, axis=1).max()))
    return np.array(C), np.array(R)


def _rect_sdf(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Signed distance of a 2-D point given by its offsets past two half-widths."""
    return np.hypot(np.maximum(x, 0.0), np.maximum(y, 0.0)) + np.minimum(np.maximum(x, y), 0.0)


def _box_sdf(P: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(P) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _entry(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """First ``t ≥ 0`` of an interval ``[lo, hi]`` along the ray (inf if empty)."""
    hit = (lo <= hi) & (hi >= 0.0)
    return np.where(hit, np.maximum(lo, 0.0), np.inf)


def _slabs(O: np.ndarray, D: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Ray interval inside the axis-aligned slabs ``lo ≤ x ≤ hi`` (per column).

    Branch-free with IEEE infinities: a ray parallel to a slab gets
    ``±inf`` for both ends (inside: the slab never bounds it; outside: the
    interval is empty). ``fmin``/``fmax`` skip the NaN of ``0 · inf`` (a
    parallel ray exactly on a face), which then counts as inside."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / D
        t1, t2 = (lo - O) * inv, (hi - O) * inv
    return np.fmin(t1, t2).max(axis=1), np.fmax(t1, t2).min(axis=1)


def _ray_sphere(O: np.ndarray, D: np.ndarray, r: float) -> np.ndarray:
    b = (O * D).sum(axis=1)
    c = (O * O).sum(axis=1) - r * r
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    return _entry(np.where(disc >= 0, -b - sq, np.inf), np.where(disc >= 0, -b + sq, -np.inf))


def _ray_infinite_cylinder(O: np.ndarray, D: np.ndarray, r: float):
    """Ray interval inside ``x² + y² ≤ r²`` (all t for a ray along z inside it)."""
    a = D[:, 0] ** 2 + D[:, 1] ** 2
    b = O[:, 0] * D[:, 0] + O[:, 1] * D[:, 1]
    c = O[:, 0] ** 2 + O[:, 1] ** 2 - r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        lo, hi = (-b - sq) / a, (-b + sq) / a
    ok = disc >= 0
    lo, hi = np.where(ok, lo, np.inf), np.where(ok, hi, -np.inf)
    par = a < 1e-15
    return np.where(par, np.where(c <= 0, -np.inf, np.inf), lo), \
        np.where(par, np.where(c <= 0, np.inf, -np.inf), hi)


def _ray_polytope(O: np.ndarray, D: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Entry into ``{x : A x ≤ b}``: the latest plane entered before the first left."""
    num = b[None, :] - O @ A.T  # ≥ 0: the origin is on the inner side of the plane
    den = D @ A.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    enter = np.where(den < 0, t, np.where((den == 0) & (num < 0), np.inf, -np.inf))
    leave = np.where(den > 0, t, np.where((den == 0) & (num < 0), -np.inf, np.inf))
    return _entry(enter.max(axis=1), leave.min(axis=1))


def shape_from_coal(geometry, what: str) -> Shape:
    """The :class:`Shape` of a coal geometry (a BVH mesh becomes its hull:
    contains the mesh, as the filter's ``collision_geometry: hull``)."""
    import coal

    g = geometry
    if isinstance(g, coal.Sphere):
        return Shape("sphere", np.array([g.radius]))
    if isinstance(g, coal.Box):
        return Shape("box", np.asarray(g.halfSide, dtype=float).copy())
    if isinstance(g, coal.Capsule):
        return Shape("capsule", np.array([g.radius, g.halfLength]))
    if isinstance(g, coal.Cylinder):
        return Shape("cylinder", np.array([g.radius, g.halfLength]))
    if isinstance(g, coal.Ellipsoid):
        return Shape("ellipsoid", np.asarray(g.radii, dtype=float).copy())
    if isinstance(g, coal.ConvexBase):
        return Shape.convex(np.array([np.asarray(p) for p in g.points()]))
    if isinstance(g, coal.BVHModelBase):
        return Shape.convex(np.array([np.asarray(g.vertices(i)) for i in range(g.num_vertices)]))
    raise ShapeError(f"{what}: geometry {type(g).__name__} is not supported by the cloud code "
                     f"(sphere, box, cylinder, capsule, ellipsoid, convex, mesh)")


def _coal_hull(shape: Shape):
    import coal

    pts = coal.StdVec_Vec3s()
    for v in shape.V:
        pts.append(np.asarray(v, dtype=float))
    return coal.ConvexBase.convexHull(pts, False, "Qt")


def exact_distances(shape: Shape, P: np.ndarray) -> np.ndarray:
    """Signed distances of local points ``P`` (N, 3), exact for every kind:
    :meth:`Shape.sdf`, except outside a polytope, where coal's GJK gives the
    true distance (one call per point: for tests and measurements)."""
    import coal

    d = shape.sdf(P)
    if shape.kind != "convex":
        return d
    hull, probe = _coal_hull(shape), coal.Sphere(1e-12)
    req, ident = coal.DistanceRequest(), coal.Transform3s()
    for i in np.flatnonzero(d > 0):
        res = coal.DistanceResult()
        coal.distance(hull, ident, probe, coal.Transform3s(np.eye(3), P[i]), req, res)
        d[i] = res.min_distance
    return d


def exact_min_distance(shape: Shape, P: np.ndarray) -> float:
    """``min_i d(P_i, shape)``, exact (see :func:`exact_distances`). For a
    polytope the plane bound (a lower bound outside) orders the points and
    GJK runs only until the bound reaches the best distance found."""
    lb = shape.sdf(P)
    if shape.kind != "convex" or len(P) == 0 or lb.min() <= 0:
        return float(lb.min()) if len(P) else float("inf")
    best = np.inf
    for i in np.argsort(lb):
        if lb[i] >= best:
            break
        best = min(best, float(exact_distances(shape, P[i:i + 1])[0]))
    return best
