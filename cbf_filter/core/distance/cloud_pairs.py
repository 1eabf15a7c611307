"""The cloud inside the sampled SDF: one distance "pair" per moving arm body.

:class:`~cbf_filter.core.distance.model.DistanceModel` computes ``h(q)`` as the
minimum over its pairs. With a cloud it appends one pair per moving body
``b`` (kind ``'cloud'``, label ``'<link>-cloud'``) whose distance is

    d_b(q) − m,    m = v · (age + T)   (:meth:`.cloud_monitor.CloudSnapshot.margin`)

with ``d_b`` a certain lower bound of the body's distance to the measured
points (the voxel centres less half a voxel diagonal ``h``, see
:mod:`.cloud_clearance`), and ``m`` the pair's offset (as a moving primitive's
travel is). Which value of ``d_b`` each query gets:

* at one configuration (the tick's centre, the report, the end point and the
  chord points of the step check): ``exact_distances`` — ``d(B, C) − h``
  exactly for the bodies closer than ``exact_cap``, the sphere-cover bound
  (capped at ``exact_cap − h``) beyond;
* at the samples: ``max(cover_b(q_i), d_b(q_c) − Σ_j ρ_bj |q_ij − q_cj|)``.
  Both terms are lower bounds of the true distance (the cover by
  construction, the second by the Lipschitz argument of :mod:`.cloud_clearance`,
  the cloud does not move), so their maximum is one, and never below the
  per-sample bound ``LB_ib`` the lazy batch prunes with: a sample's value
  only rises when it is evaluated, as for the primitive pairs.

Bodies. The cloud's :class:`~..obstacles.cloud.arm.ArmBodies` are built from the same
:class:`~cbf_filter.core.robot.model.Robot` (:func:`arm_bodies_for`): body ``k``
of the cloud module is ``robot.bodies[k]``, which is also body ``k`` of the
``DistanceModel`` (``Pair.body_a``), and the cloud pair of
``KDTreeClearance.ids[j]`` has the Lipschitz constant and per-joint reach of
that body (``CollisionBody.reach``), exactly as its obstacle pairs.

Everything here depends only on the cloud, the margin and ``q``: a replay
with the same snapshot and tick time gets the same values bit for bit.
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from ..robot.model import Robot
from ..obstacles.cloud.arm import ArmBodies
from .cloud_clearance import CloudClearance, KDTreeClearance
from .cloud_hulls import HullBodies, HullBounds, HullTick


@dataclass(frozen=True)
class CloudPairSet:
    """The cloud pairs of one batch of a tick's samples, with what
    :meth:`CloudPairs.rows_min` needs to evaluate its rows later: when the
    cloud has hulls, the batch's hull bounds (the lazy batch hands this back
    untouched)."""

    ids: np.ndarray  # cloud pair indices (int)
    tick: HullTick | None  # the batch's hull bounds, when the cloud has hulls

    def __len__(self) -> int:
        return len(self.ids)


def arm_bodies_for(robot: Robot) -> ArmBodies:
    """The cloud module's bodies of ``robot``: ``ArmBodies(robot)``, whose body
    ``k`` is ``robot.bodies[k]`` (the same coal geometry and placement), so its
    indices are the ``DistanceModel``'s. Build a ``CloudMonitor`` (or a
    ``KDTreeClearance``) with these for :meth:`SafetyFilter.set_cloud`."""
    return ArmBodies(robot)


def check_bodies(robot: Robot, bodies: ArmBodies) -> None:
    """Raise ValueError (one line) unless ``bodies`` are ``robot``'s, in its order."""
    names = [b.name for b in robot.bodies]
    if bodies.robot.n != robot.n or list(bodies.names) != names:
        raise ValueError(f"cloud: its arm bodies ({len(bodies.names)}: "
                         f"{', '.join(bodies.names[:3])}...) are not the filter robot's "
                         f"({len(names)}); build them with arm_bodies_for(robot)")


class CloudPairs:
    """The per-body cloud distances :class:`DistanceModel` needs (module docstring).

    Args:
        robot: the filter's robot.
        clearance: a :class:`~.cloud_clearance.KDTreeClearance` over one cloud, built
            on ``arm_bodies_for(robot)``.
        exact_cap: bodies closer than this (m) get the exact distance at a
            single configuration (farther: the cover bound).
    """

    def __init__(self, robot: Robot, clearance: CloudClearance, exact_cap: float = 0.1) -> None:
        if not isinstance(clearance, KDTreeClearance):
            raise ValueError(f"cloud: representation '{getattr(clearance, 'name', '?')}' is not "
                             "supported in the filter (needs 'kdtree': exact distances, witnesses)")
        check_bodies(robot, clearance.bodies)
        self.robot = robot
        self.clearance = clearance
        self.exact_cap = float(exact_cap)
        #: robot body index of each cloud pair (in DistanceModel's order)
        self.body = np.asarray(clearance.ids, dtype=int)
        self.rho = clearance.rho
        self._cache: tuple[bytes, np.ndarray] | None = None
        self._placed: tuple[bytes, tuple] | None = None
        self._chain = clearance.bodies.chain
        self._by_joint_cache: list | None = None
        # The samples' bound: the clusters' hulls (coal, directional bound) when
        # the chain allows batched kinematics; the sphere cover otherwise.
        hulls = getattr(clearance, "hulls", None)
        self.hull = (HullBounds(robot, self._chain, self.body, hulls, clearance.half_diagonal,
                                self._frames(clearance.bodies))
                     if hulls is not None and self._chain is not None and len(self.body) else None)

    def __len__(self) -> int:
        return len(self.body)

    def _frames(self, bodies: ArmBodies) -> HullBodies:
        """The hull bounds' body table, built once per robot and body set and
        kept with the arm's bodies (the monitor's, the same for every cloud)."""
        key = (id(self.robot), tuple(self.body.tolist()))
        f = bodies.derived.get(key)
        if not (isinstance(f, HullBodies) and f.fits(self.robot, self._chain, self.body)):
            f = bodies.derived[key] = HullBodies(self.robot, self._chain, self.body)
        return f

    @property
    def _by_joint(self) -> list:
        """Each cover sphere's centre in its joint's frame, grouped by joint
        (the batched kinematics then place only the spheres, rows last): the
        sphere cover's path only, built on first use."""
        if self._by_joint_cache is None:
            c, ab = self.clearance, self.clearance.bodies
            body = c.ids[c.cover_owner]
            joint = ab.joint[body]
            local = np.einsum("sij,sj->si", ab.local_R[body], c.cover_local) + ab.local_t[body]
            self._by_joint_cache = [(int(k), np.flatnonzero(joint == k), local[joint == k])
                                    for k in np.unique(joint)]
        return self._by_joint_cache

    # ------------------------------------------------------ one configuration
    def _placements(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bodies' placements at ``q`` (the last ``q`` cached)."""
        key = np.asarray(q, dtype=float).tobytes()
        if self._placed is None or self._placed[0] != key:
            self._placed = (key, self.clearance.bodies.placements(q))
        return self._placed[1]

    def _cover_points(self, Q: np.ndarray) -> np.ndarray:
        """(N, S, 3) cover sphere centres at the rows of ``Q`` (batched chain
        kinematics of the joints only: cheaper than every body's placement)."""
        c = self.clearance
        if self._chain is None:
            R, t = c.bodies.placements_batch(Q)
            return c.cover_world(R, t)
        Rs, ts = self._chain.joint_poses_rows_last(Q, self._by_joint[-1][0])
        X = np.empty((len(Q), len(c.cover_radius), 3))
        for k, idx, P in self._by_joint:
            X[:, idx] = np.einsum("rcn,sc->nsr", Rs[k], P) + ts[k].T[:, None, :]
        return X

    def distances(self, q: np.ndarray) -> np.ndarray:
        """(B,) raw ``d_b(q)`` (no margin): the hulls' distances (exact within
        ``HullBounds.far``), or without hulls the exact distances within
        ``exact_cap``. The last configuration is cached (a tick asks for its
        centre more than once)."""
        q = np.asarray(q, dtype=float)
        key = q.tobytes()
        if self._cache is None or self._cache[0] != key:
            hb = self.hull
            self._cache = (key, hb.values(q) if hb is not None and len(hb.hulls) else
                           self.clearance.exact_distances(q, self.exact_cap))
        return self._cache[1].copy()

    def near(self, q: np.ndarray, js: np.ndarray, lb: np.ndarray, stop: float) -> float:
        """``min_j d_j(q)`` (raw) over the cloud pairs ``js`` with lower bounds
        ``lb`` (raw), exact where it can fall below ``stop``: the cover bound
        first (one KD-tree query), the exact distance for the bodies whose
        value is still below ``stop`` and ``exact_cap``. A result ``≥ stop``
        is only known to be at least ``stop``... or exact; below it is exact."""
        c = self.clearance
        if c.size == 0:
            return math.inf
        if self._hulls():
            return self._near_hull(q, js, lb, stop)
        R, t = self._placements(q)
        X = c.cover_world(R, t)
        val = np.maximum(self._cover_bounds(X, stop)[js], lb)
        best = math.inf
        for j, v, low in zip(js.tolist(), val.tolist(), lb.tolist()):
            if v < min(stop, best) and v < self.exact_cap - c.half_diagonal:
                v = max(self._exact_one(R, t, j), low)
            best = min(best, v)
        return best

    def _hulls(self) -> bool:
        """Whether the values come from the clusters' hulls (module docstring)."""
        return self.hull is not None and len(self.hull.hulls) > 0

    def _near_hull(self, q: np.ndarray, js: np.ndarray, lb: np.ndarray, stop: float) -> float:
        """:meth:`near` with the hulls: the bodies in increasing ``lb``, each
        body's hull distance (coal) until the next bound is at or above
        ``min(stop, best)``."""
        hb, h = self.hull, self.clearance.half_diagonal
        assert hb is not None
        pose = hb.body_at(q)  # (only the bodies visited are placed)
        best = math.inf
        for i in np.argsort(lb, kind="stable").tolist():
            j, low = int(js[i]), float(lb[i])
            if low >= min(stop, best):
                return min(best, low)  # the bodies left are at least this far
            R, t, gap = pose(j)
            v = hb.body_min(j, R, t, gap, min(stop, best) + h) - h
            best = min(best, max(v, low))
        return best

    def _cover_bounds(self, X: np.ndarray, upto: float, sel: np.ndarray | None = None) -> np.ndarray:
        """Per-body cover bounds (…, B) (raw) of sphere centres ``X`` (…, S, 3),
        resolved only up to ``upto``: a KD-tree search with the smaller upper
        bound ``upto + r_max + h`` stops early (a sphere farther than that gets
        the bound itself, still a lower bound, and a body value ``≥ upto``).
        ``sel`` (…, S): the spheres to query (the others count as infinitely far)."""
        c = self.clearance
        cap = c.query_cap
        if math.isfinite(upto):
            cap = min(cap, max(upto, 0.0) + float(c.cover_radius.max()) + c.half_diagonal)
        d = np.full(X.shape[:-1], np.inf)
        if sel is None:
            sel = np.ones(X.shape[:-1], dtype=bool)
        if sel.any():
            got, _ = c.tree.query(X[sel], k=1, distance_upper_bound=cap)
            d[sel] = np.minimum(got, cap)
        return c.per_body(d)

    def _exact_one(self, R: np.ndarray, t: np.ndarray, j: int) -> float:
        """Exact ``d(B_j, C) − h`` (capped at ``exact_cap − h``) at the placements."""
        b = int(self.clearance.ids[j])
        return self._exact_body(R[b], t[b], j)

    def _exact_body(self, Rb: np.ndarray, tb: np.ndarray, j: int) -> float:
        """:meth:`_exact_one` from body ``j``'s own world rotation and origin."""
        c = self.clearance
        shape = c.bodies.shapes[int(c.ids[j])]
        idx = c.tree.query_ball_point(tb, shape.bounding_radius() + self.exact_cap)
        if not idx:
            return self.exact_cap - c.half_diagonal
        from ..obstacles.cloud.shapes import exact_min_distance

        d = exact_min_distance(shape, (c.centres[idx] - tb) @ Rb)
        return min(d, self.exact_cap) - c.half_diagonal

    # ----------------------------------------------------------- many samples
    def rows_min(self, Q: np.ndarray, LB: np.ndarray, js: CloudPairSet, caps: np.ndarray,
                 margin: float, batch_rows: np.ndarray) -> np.ndarray:
        """Per row of ``Q`` (n, dof) the smallest cloud value less ``margin``
        over the pairs ``js``, given their bounds ``LB`` (n, len(js)) (less the
        margin). ``batch_rows`` (n,): the rows' indices in the batch ``js``
        was built over (:meth:`sample_bounds`: the rows of its hull bounds).
        Entries with ``LB ≥ cap`` keep ``LB`` (no query); the others
        get ``max(cover − margin, LB)``; all the sphere centres needed go to
        the KD-tree in one call. Exact where ``< cap``; ``≥ cap`` otherwise."""
        n = len(Q)
        if n == 0 or len(js) == 0:
            return np.full(n, np.inf)
        c = self.clearance
        need = LB < caps[:, None]
        rows = np.flatnonzero(need.any(axis=1))
        out = LB.copy()
        tick, ids = js.tick, js.ids
        if rows.size and c.size and tick is not None:
            # Per row: the hulls' minimum over the needed pairs, raised to the
            # row's smallest bound (both lower bounds of the row's value), and
            # the pairs not needed at their bounds (all at or above the cap).
            got = tick.rows(np.asarray(batch_rows)[rows], need[rows], caps[rows] + margin)
            lb = LB[rows]
            rest = np.where(need[rows], np.inf, lb).min(axis=1)
            res = out.min(axis=1)
            res[rows] = np.minimum(np.maximum(got - margin, lb.min(axis=1)), rest)
            return res
        elif rows.size and c.size:
            X = self._cover_points(Q[rows])  # (r, S, 3)
            full = np.zeros((rows.size, len(c.ids)), dtype=bool)
            full[:, ids] = need[rows]
            sel = full[:, c.cover_owner]
            got = self._cover_bounds(X, float(caps[rows].max()) + margin, sel)[:, ids] - margin
            sub = out[rows]
            sub[need[rows]] = np.maximum(got[need[rows]], sub[need[rows]])
            out[rows] = sub
        return out.min(axis=1)

    def sample_bounds(self, Q: np.ndarray, q_center: np.ndarray,
                      js: np.ndarray) -> tuple[CloudPairSet, np.ndarray | None]:
        """The cloud pairs ``js`` with the batch's hull bounds (for
        :meth:`rows_min`), and (N, len(js)) raw lower bounds at the rows of
        ``Q`` with no coal call per sample (the hulls' directional bound,
        :class:`.cloud_hulls.HullTick`), or None (no hulls: the sphere cover)."""
        ids = np.asarray(js, dtype=int)
        if self.hull is None or self.clearance.size == 0:
            return CloudPairSet(ids, None), None
        tick = self.hull.tick(Q, q_center, ids)
        return CloudPairSet(ids, tick), tick.bounds()

    def batch(self, Q: np.ndarray, js: np.ndarray) -> np.ndarray:
        """(N, len(js)) raw values at the rows of ``Q`` (reference form: the
        hulls' distances, or the cover bounds)."""
        if self._hulls():
            assert self.hull is not None
            return self.hull.batch(Q, js)
        return self.clearance.batch(Q)[:, js]

    # ------------------------------------------------------------- witnesses
    def witness(self, q: np.ndarray, j: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """``(d, p_body, p_cloud, normal)`` of cloud pair ``j`` at ``q``: the
        nearest voxel centre to body ``j`` (exact), the body's nearest point to
        it, the unit normal from the body to the centre, and ``d = |p_cloud −
        p_body| − h`` (negative inside). With no cloud point: ``(inf, t, t, 0)``."""
        import coal

        c = self.clearance
        b = int(c.ids[j])
        if c.size and self._hulls():
            assert self.hull is not None
            return self.hull.witness(q, j)
        R, t = self._placements(q)
        if c.size == 0:
            return math.inf, t[b].copy(), t[b].copy(), np.zeros(3)
        shape = c.bodies.shapes[b]
        # Any centre's distance bounds the nearest one's: the centre nearest
        # the body's origin, then every centre within that distance of the body.
        _, i0 = c.tree.query(t[b])
        local = lambda P: (np.atleast_2d(P) - t[b]) @ R[b]  # noqa: E731
        from ..obstacles.cloud.shapes import exact_distances

        u0 = float(exact_distances(shape, local(c.centres[i0]))[0])
        idx = np.asarray(c.tree.query_ball_point(t[b], max(u0, 0.0) + shape.bounding_radius()
                                                  + 1e-9), dtype=int)
        if idx.size == 0:
            idx = np.array([i0])
        d = exact_distances(shape, local(c.centres[idx])) if shape.kind != "convex" \
            else self._convex_nearest(shape, local(c.centres[idx]))
        centre = c.centres[int(idx[int(np.argmin(d))])]
        geom = self.robot.geom_model.geometryObjects[self.robot.bodies[b].geom_index].geometry
        res = coal.DistanceResult()
        coal.distance(geom, coal.Transform3s(R[b], t[b]), coal.Sphere(1e-12),
                      coal.Transform3s(np.eye(3), centre), coal.DistanceRequest(), res)
        pa = np.array(res.getNearestPoint1())
        nrm = np.array(res.normal)
        return float(res.min_distance) - c.half_diagonal, pa, centre.copy(), nrm

    @staticmethod
    def _convex_nearest(shape, P: np.ndarray) -> np.ndarray:
        """Distances for argmin over a hull: the plane bound, GJK only below the best."""
        from ..obstacles.cloud.shapes import exact_distances

        lb = shape.sdf(P)
        out = lb.copy()
        best = np.inf
        for i in np.argsort(lb):
            if lb[i] >= best:
                break
            out[i] = float(exact_distances(shape, P[i:i + 1])[0])
            best = min(best, out[i])
        out[lb >= best] = np.maximum(out[lb >= best], best)
        return out
