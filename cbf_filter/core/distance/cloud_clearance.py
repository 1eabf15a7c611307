"""Per-body lower bounds of the distance from the arm to the cloud.

The cloud is a set of voxel centres ``C`` (see :mod:`..obstacles.cloud.preprocess`): every
measured point lies within ``h`` (half a voxel diagonal) of a centre, so for
a body ``B``

    d(B, points) ≥ d(B, C) − h.

Each representation bounds ``d(B, C)`` from below through a **sphere
cover** of the body (spheres ``(c_k, r_k)`` whose union contains ``B``,
:meth:`~..obstacles.cloud.shapes.Shape.sphere_cover`): ``d(B, C) ≥ min_k (d(c_k, C) − r_k)``.

* :class:`KDTreeClearance` — ``scipy.spatial.cKDTree`` over the centres,
  nearest-neighbour queries of the sphere centres with
  ``distance_upper_bound`` (a sphere farther than ``cutoff`` gets the bound
  ``cutoff − r_k``: the distance is only known to be at least that).
* :class:`FieldClearance` — a Euclidean distance transform of the occupied
  cells on the voxel grid (``scipy.ndimage.distance_transform_edt``): ``D(g)``
  is the distance from cell centre ``g`` to the nearest occupied centre, and
  for any point ``x`` of cell ``g``, ``d(x, C) ≥ D(g) − |x − g|`` (1-Lipschitz).
  Built once per cloud, queried by indexing.

Both return the same thing: for each moving body a certain lower bound of
its distance to the measured points, never above the true one (tested
against the exact distance). The result is 1-Lipschitz in the body's
displacement like the primitive pairs of :mod:`cbf_filter.core.distance.model`:
a point of body ``b`` moves by at most ``Σ_j ρ_bj |Δq_j|`` (:attr:`rho`)
and the cloud does not move, so ``|d_b(q) − d_b(q_c)| ≤ ‖ρ_b‖ ‖q − q_c‖``
(:attr:`lipschitz`), so ``d_b(q_c) − Σ_j ρ_bj |Δq_j|`` from a bound at the
centre is a lower bound of the true distance anywhere in the ball: the pruning
of the primitive pairs carries over. The KD-tree bound is itself 1-Lipschitz
in the body's motion (a nearest-neighbour distance of points fixed to the
body, less constants); the field's bound jumps by up to ``h`` at cell faces.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..obstacles.cloud.arm import ArmBodies
from .cloud_hulls import cluster_hulls
from ..obstacles.cloud.preprocess import VoxelCloud
from ..obstacles.cloud.shapes import exact_min_distance


class CloudClearance:
    """The common part: sphere covers of the moving bodies, placements, per-body minima.

    Args:
        bodies: the arm.
        cover_spacing: largest cell edge of the sphere covers (m); smaller
            gives tighter bounds and more queries.
        cutoff: distances beyond this are not resolved (m): the bound is then
            ``cutoff − r_k − h`` (still a lower bound).
    """

    name = "base"

    def __init__(self, bodies: ArmBodies, cover_spacing: float = 0.04,
                 cutoff: float = 0.5) -> None:
        self.bodies = bodies
        self.cutoff = float(cutoff)
        self.ids = bodies.moving
        C, R, owner = [], [], []
        for j, b in enumerate(self.ids):
            c, r = bodies.shapes[b].sphere_cover(cover_spacing)
            C.append(c)
            R.append(r)
            owner.append(np.full(len(r), j))
        self.cover_local = np.vstack(C) if C else np.zeros((0, 3))
        self.cover_radius = np.concatenate(R) if R else np.zeros(0)
        self.cover_owner = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        self._starts = np.searchsorted(self.cover_owner, np.arange(len(self.ids)))
        #: (B, n) per-joint reach and (B,) its norm: the Lipschitz constants
        self.rho = bodies.reach[self.ids]
        self.lipschitz = np.linalg.norm(self.rho, axis=1)
        self.half_diagonal = 0.0
        self.size = 0

    @property
    def names(self) -> list[str]:
        return [self.bodies.names[b] for b in self.ids]

    def set_cloud(self, cloud: VoxelCloud) -> None:
        """Build the structure over the cloud's centres (once per cloud)."""
        self.half_diagonal = cloud.half_diagonal
        self.size = len(cloud.centres)
        self._build(cloud)

    def _build(self, cloud: VoxelCloud) -> None:
        raise NotImplementedError

    def _sphere_distances(self, X: np.ndarray) -> np.ndarray:
        """Lower bounds (M,) of ``d(x, C)`` at the points ``X`` (M, 3), capped."""
        raise NotImplementedError

    def cover_world(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The cover spheres' centres at the given body placements.

        Args:
            R: every body's world rotation (…, B, 3, 3).
            t: every body's world origin (…, B, 3).

        Returns:
            The sphere centres (…, S, 3), body by body as :meth:`per_body` reads them.
        """
        Rb = R[..., self.ids[self.cover_owner], :, :]
        tb = t[..., self.ids[self.cover_owner], :]
        return np.einsum("...sij,sj->...si", Rb, self.cover_local) + tb

    def per_body(self, d: np.ndarray) -> np.ndarray:
        """Per-body lower bounds from the spheres' distances (the cover is
        stored body by body, so one ``minimum.reduceat`` does it).

        Args:
            d: each sphere centre's distance bound to the cloud (…, S).

        Returns:
            Per moving body (…, B): the smallest ``d − r_s − h`` over its spheres.
        """
        lb = d - self.cover_radius - self.half_diagonal
        return np.minimum.reduceat(lb, self._starts, axis=-1)

    def body_distances(self, q: np.ndarray) -> np.ndarray:
        """Lower bounds (B,) of each moving body's distance to the cloud at ``q``
        (``inf`` for an empty cloud)."""
        R, t = self.bodies.placements(q)
        return self.at_placements(R, t)

    def at_placements(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """:meth:`body_distances` from all bodies' placements (B, 3, 3), (B, 3)."""
        if self.size == 0:
            return np.full(len(self.ids), np.inf)
        return self.per_body(self._sphere_distances(self.cover_world(R, t)))

    def batch(self, Q: np.ndarray) -> np.ndarray:
        """Lower bounds (N, B) at each row of ``Q`` (N, n): one query of all
        N·S sphere centres (batched kinematics)."""
        Q = np.atleast_2d(Q)
        if self.size == 0:
            return np.full((Q.shape[0], len(self.ids)), np.inf)
        R, t = self.bodies.placements_batch(Q)
        X = self.cover_world(R, t)  # (N, S, 3)
        d = self._sphere_distances(X.reshape(-1, 3)).reshape(X.shape[:2])
        return self.per_body(d)

    def motion_bound(self, dQ: np.ndarray) -> np.ndarray:
        """``Σ_j ρ_bj |Δq_j|`` (N, B): how far each body's bound can move."""
        return np.abs(np.atleast_2d(dQ)) @ self.rho.T

    def batch_pruned(self, Q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                     cap: np.ndarray) -> np.ndarray:
        """(N, B) per-body bounds at the rows of ``Q``, computed only where they
        can fall below ``cap`` (N,) (the smallest clearance the caller still
        needs resolved, e.g. the primitive pairs' minimum for that sample).

        ``LB_ib = d_b(q_c) − Σ_j ρ_bj |q_ij − q_cj|`` is a lower bound of the
        distance (the Lipschitz argument of the module docstring); entries with
        ``LB_ib ≥ cap_i`` are returned as ``LB_ib`` without a query. The rest
        equal :meth:`batch`. All sphere centres still needed go to the
        structure in one call."""
        Q = np.atleast_2d(Q)
        LB = np.asarray(d_center)[None, :] - self.motion_bound(Q - q_center)
        need = LB < np.asarray(cap, dtype=float).reshape(-1, 1)
        rows = np.flatnonzero(need.any(axis=1))
        if rows.size == 0 or self.size == 0:
            return LB if self.size else np.full_like(LB, np.inf)
        R, t = self.bodies.placements_batch(Q[rows])
        X = self.cover_world(R, t)  # (n, S, 3)
        sel = need[rows][:, self.cover_owner]  # (n, S): spheres of the bodies still needed
        d = np.full(sel.shape, np.inf)
        d[sel] = self._sphere_distances(X[sel])
        got = self.per_body(d)
        out = LB.copy()
        sub = out[rows]
        sub[need[rows]] = got[need[rows]]
        out[rows] = sub
        return out


class KDTreeClearance(CloudClearance):
    """Nearest voxel centre of each cover sphere's centre (``cKDTree``)."""

    name = "kdtree"

    def _build(self, cloud: VoxelCloud) -> None:
        from scipy.spatial import cKDTree

        #: The KD-tree over the voxel centres; None for an empty cloud (the
        #: queries run only while size > 0); scipy is untyped. The filter's
        #: cloud pairs (:mod:`.cloud_pairs`) query it for exact distances and witnesses.
        self.tree: Any = cKDTree(cloud.centres) if len(cloud.centres) else None
        #: The voxel centres (M, 3) the tree indexes.
        self.centres = cloud.centres
        #: A sphere query stops here (m): the cutoff plus the largest cover radius.
        self.query_cap = self.cutoff + float(self.cover_radius.max(initial=0.0))
        # The clusters' hulls: the filter's bound at the samples (:mod:`.cloud_hulls`).
        self.hulls = cluster_hulls(cloud)

    def _sphere_distances(self, X: np.ndarray) -> np.ndarray:
        d, _ = self.tree.query(X, k=1, distance_upper_bound=self.query_cap)
        return np.minimum(d, self.query_cap)  # inf: the nearest is at least the cap away

    def exact_distances(self, q: np.ndarray, cap: float = 0.1) -> np.ndarray:
        """(B,) ``d(B, C) − h`` exactly (no cover overhang) for the bodies closer
        than ``cap``; the others get ``min(cover bound, cap − h)``, still lower
        bounds. For one configuration (the tick's centre, the end point): a
        ball query around each body's bounding sphere and
        :func:`~..obstacles.cloud.shapes.exact_min_distance` over the centres it returns."""
        R, t = self.bodies.placements(q)
        out = self.at_placements(R, t)
        if self.size == 0:
            return out
        for j, b in enumerate(self.ids):
            if out[j] >= cap - self.half_diagonal:
                continue
            shape = self.bodies.shapes[b]
            idx = self.tree.query_ball_point(t[b], shape.bounding_radius() + cap)
            if not idx:
                out[j] = cap - self.half_diagonal
                continue
            d = exact_min_distance(shape, (self.centres[idx] - t[b]) @ R[b])
            out[j] = min(d, cap) - self.half_diagonal
        return out


class FieldClearance(CloudClearance):
    """Euclidean distance transform of the occupied cells on the voxel grid.

    The field covers the occupied cells' bounding box grown by ``cutoff``
    (clipped to the grid): a point outside that box is at least ``cutoff``
    from every centre, which is all the capped bound needs. Inside it the
    lookup is the cell ``g`` containing the point, ``d(x, C) ≥ D(g) − |x − g|``."""

    name = "field"

    def _build(self, cloud: VoxelCloud) -> None:
        from scipy.ndimage import distance_transform_edt

        g = cloud.grid
        self.query_cap = self.cutoff + float(self.cover_radius.max(initial=0.0))
        if len(cloud.keys) == 0:
            return
        ny, nz = g.dims[1], g.dims[2]
        ijk = np.column_stack([cloud.keys // (ny * nz), (cloud.keys // nz) % ny,
                               cloud.keys % nz])
        grow = int(np.ceil(self.query_cap / g.voxel))
        lo = np.maximum(ijk.min(0) - grow, 0)
        hi = np.minimum(ijk.max(0) + grow + 1, np.array(g.dims))
        free = np.ones(tuple(hi - lo), dtype=bool)
        free[tuple((ijk - lo).T)] = False
        self._D = distance_transform_edt(free, sampling=g.voxel).astype(np.float32)
        self._last = hi - lo - 1
        self._origin = g.lo + lo * g.voxel
        self._box = (self._origin, g.lo + hi * g.voxel)
        self._voxel = g.voxel

    def _sphere_distances(self, X: np.ndarray) -> np.ndarray:
        idx = np.floor((X - self._origin) / self._voxel).astype(np.int64)
        np.clip(idx, 0, self._last, out=idx)
        centre = self._origin + (idx + 0.5) * self._voxel
        gap = np.linalg.norm(X - centre, axis=1)
        d = self._D[idx[:, 0], idx[:, 1], idx[:, 2]] - gap
        # outside the field's box every centre is at least the cap away
        outside = np.any((X < self._box[0]) | (X > self._box[1]), axis=1)
        return np.minimum(np.where(outside, self.query_cap, d), self.query_cap)


REPRESENTATIONS = {"kdtree": KDTreeClearance, "field": FieldClearance}


def exact_body_distances(bodies: ArmBodies, q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Reference: each moving body's exact distance (B,) to ``points`` (M, 3)
    at ``q`` (:func:`~..obstacles.cloud.shapes.exact_min_distance`; for tests and the benchmark)."""
    R, t = bodies.placements(q)
    out = np.full(len(bodies.moving), np.inf)
    if len(points) == 0:
        return out
    for j, b in enumerate(bodies.moving):
        out[j] = exact_min_distance(bodies.shapes[b], (points - t[b]) @ R[b])
    return out
