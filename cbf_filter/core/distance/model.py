"""Signed distance ``h(q) = min(sd_out(q), sd_in(q))`` (paper eqs. 8–10) with coal.

``sd_out`` is the smallest signed distance (negative = penetration depth)
between a moving robot body and an obstacle, ``sd_in`` the smallest between two
robot bodies whose pair is not excluded (same link, or listed in the SRDF).
Bodies fixed to the world are left out of robot-vs-obstacle pairs: nothing the
filter commands can change their distance.

All pairs live in one pinocchio ``GeometryModel`` (robot bodies plus the
obstacles as world-fixed objects), so a whole configuration is one C++ call
(``pin.computeDistances``: kinematics, placements and every active pair).

Pruning for the batch form. A body's point moves by at most
``Σ_j ρ_j |Δq_j|`` when the joints move by ``Δq`` (``ρ_j`` bounds its
distance from joint ``j``'s axis, see ``robot.CollisionBody.reach``), and a
set distance is 1-Lipschitz in the displacement of either set. For a pair
``p`` and any ``q`` in the ball ``‖q − q_c‖ ≤ r``::

    |d_p(q) − d_p(q_c)| ≤ L_p r,   L_p = ‖ρ_p‖

(for a self pair only the joints between the two bodies count: the common
upstream joints move both rigidly). A pair whose lower bound ``d_p(q_c) −
L_p r`` exceeds the smallest upper bound ``min_p' d_p'(q_c) + L_p' r`` can
never attain the minimum inside the ball and is switched off. The batch
result is therefore the brute-force all-pairs minimum, computed by the same
coal calls.
"""

from __future__ import annotations

from functools import partial
from operator import attrgetter
from typing import Sequence

import coal
import numpy as np
import pinocchio as pin

from .cloud import CloudPairsMixin
from ..robot.kinematics import ChainKinematics, pair_columns
from .lazy import LazyBatch
from .pair import DistanceReport, ObstacleGeometry, Pair
from ..robot.model import Robot


_MIN_DISTANCE = attrgetter("min_distance")  # a result's signed distance


class DistanceModel(CloudPairsMixin):
    """h(q) for one configuration or a batch, over a robot and a set of obstacles
    (and a depth cloud: :mod:`.cloud`)."""

    def __init__(self, robot: Robot, obstacles: Sequence[ObstacleGeometry] = ()) -> None:
        self.robot = robot
        # Batched kinematics for the per-sample bound in batch_lazy (None for
        # a chain with a joint that is neither revolute nor prismatic).
        self._chain = ChainKinematics.from_robot(robot)
        self.cloud = None
        # (GeometryData, its result wrappers): see _results
        self._result_cache: tuple[pin.GeometryData, list] | None = None
        # The configuration at which every pair's result in geom_data is the
        # latest pair_distances' (None once any other query or move changed some).
        self._full_at: np.ndarray | None = None
        self._layout_cache: tuple | None = None  # (candidate bytes, pairs, ids, pair_columns)
        self.set_obstacles(obstacles)

    # ---------------------------------------------------------------- set-up
    def set_obstacles(self, obstacles: Sequence[ObstacleGeometry]) -> None:
        """Rebuild the geometry model for a new obstacle set (not per tick)."""
        r = self.robot
        self._full_at = None
        gm = pin.GeometryModel()
        for b in r.bodies:
            gm.addGeometryObject(r.geom_model.geometryObjects[b.geom_index].copy())
        self._obs_gid = []
        for o in obstacles:
            go = pin.GeometryObject(f"obstacle/{o.name}", 0, 0, o.placement, o.geometry)
            self._obs_gid.append(gm.addGeometryObject(go))
        pairs: list[Pair] = []
        for ia, A in enumerate(r.bodies):
            if A.joint < 0:
                continue
            L = float(np.linalg.norm(A.reach))
            for io, o in enumerate(obstacles):
                gm.addCollisionPair(pin.CollisionPair(ia, self._obs_gid[io]))
                pairs.append(Pair("obstacle", A.link, o.name, ia, io, L))
        for ia, ib in r.self_pairs:
            A, B = r.bodies[ia], r.bodies[ib]
            lo, hi = sorted((A.joint, B.joint))
            far = B if B.joint == hi else A
            L = float(np.linalg.norm(far.reach[lo + 1: hi + 1]))
            gm.addCollisionPair(pin.CollisionPair(ia, ib))
            pairs.append(Pair("self", A.link, B.link, ia, ib, L))
        self.geom_model = gm
        self.geom_data = pin.GeometryData(gm)
        # GJK warm starts from the previous call would make a result depend on
        # the order of queries; the batch must equal the brute-force loop.
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for req in self.geom_data.distanceRequests:
                req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
                req.enable_cached_gjk_guess = False
        self.pairs = pairs
        # The directional bound of _pair_bounds holds for convex sets only;
        # a pair with an exact (BVH) mesh gets the isotropic one.
        shapes = [go.geometry for go in gm.geometryObjects]
        convex = [not isinstance(g, coal.BVHModelBase) for g in shapes]
        other = [self._obs_gid[p.body_b] if p.kind == "obstacle" else p.body_b for p in pairs]
        self._convex = np.array([convex[p.body_a] and convex[g] for p, g in zip(pairs, other)],
                                dtype=bool)
        self.obstacle_names = [o.name for o in obstacles]
        self._lip = np.array([p.lipschitz for p in pairs])
        # Per-joint reach of each pair (P, n): |Δd_p| ≤ Σ_j ρ_pj |Δq_j|.
        self._rho = np.zeros((len(pairs), r.n))
        for k, p in enumerate(pairs):
            A = r.bodies[p.body_a]
            if p.kind == "obstacle":
                self._rho[k] = A.reach
            else:
                B = r.bodies[p.body_b]
                lo, hi = sorted((A.joint, B.joint))
                far = B if B.joint == hi else A
                self._rho[k, lo + 1: hi + 1] = far.reach[lo + 1: hi + 1]
        self._active = np.ones(len(pairs), dtype=bool)
        self._data = r.model.createData()
        self.offset = np.zeros(len(pairs))
        self._n_prim = len(pairs)
        if self.cloud is not None:  # a cloud outlives an obstacle change
            cloud, self.cloud = self.cloud, None
            self.set_cloud(cloud)

    def set_pair_offsets(self, offsets: np.ndarray) -> None:
        """Per-pair clearance kept on top of the margin (m, ≥ 0): every query
        returns ``d_p − offset_p``. The filter keeps a moving obstacle's
        travel over a reaction time this way (static pairs: 0). The Lipschitz
        bounds are unchanged (a constant shift)."""
        off = np.asarray(offsets, dtype=float).reshape(-1)
        if off.shape != (len(self.pairs),) or not np.all(np.isfinite(off)) or np.any(off < 0):
            raise ValueError(f"pair offsets: need {len(self.pairs)} finite values >= 0")
        self.offset = off.copy()

    def update_placements(self, placements: Sequence[pin.SE3]) -> None:
        """Move the obstacles (same set, new poses): cheap, per tick if needed."""
        self._full_at = None
        for gid, M in zip(self._obs_gid, placements):
            self.geom_model.geometryObjects[gid].placement = M

    def _set_active(self, mask: np.ndarray) -> None:
        mask = mask[: self._n_prim]  # (the cloud's pairs are not coal's)
        if np.array_equal(mask, self._active):
            return
        gd = self.geom_data
        for k in np.flatnonzero(mask != self._active):
            if mask[k]:
                gd.activateCollisionPair(int(k))
            else:
                gd.deactivateCollisionPair(int(k))
        self._active = mask.copy()

    # --------------------------------------------------------------- queries
    @property
    def lipschitz(self) -> np.ndarray:
        """``L_p`` (m/rad) per pair: ``|d_p(q') − d_p(q)| ≤ L_p ‖q' − q‖`` (do not
        write to it; the cloud pairs' entries change with the cloud)."""
        return self._lip

    def pair_distances(self, q: np.ndarray, raw: bool = False) -> np.ndarray:
        """Signed distance of every pair at ``q`` (brute force, all pairs),
        less the pair offsets unless ``raw``."""
        self._set_active(np.ones(self._n_prim, dtype=bool))
        qp = self.robot.to_pin(q)
        pin.computeDistances(self.robot.model, self._data, self.geom_model, self.geom_data, qp)
        self._full_at = qp
        d = np.fromiter(map(_MIN_DISTANCE, self._results()), float, self._n_prim)
        if self.cloud is not None:
            d = np.concatenate([d, self.cloud.distances(q)])
        return d if raw else d - self.offset

    def _results(self) -> list:
        """The Python wrappers of ``geom_data.distanceResults``' elements,
        made once: each refers to its element in place (and keeps the
        ``GeometryData`` alive), so it reads the latest query's value. Making
        the 133 wrappers anew cost 40 of the 67 µs that reading every pair's
        distance took (window scene; 16 µs from the kept list). Made again
        when the ``GeometryData`` or the number of primitive pairs changes."""
        gd = self.geom_data
        cache = self._result_cache
        if cache is None or cache[0] is not gd or len(cache[1]) != self._n_prim:
            cache = self._result_cache = (gd, list(gd.distanceResults))
        return cache[1]

    def some_pair_distances(self, q: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Signed distance at ``q`` of the pairs in ``mask`` only (less the
        pair offsets), in the order of ``np.flatnonzero(mask)``."""
        self._set_active(mask)
        self._full_at = None
        pin.computeDistances(self.robot.model, self._data, self.geom_model, self.geom_data,
                             self.robot.to_pin(q))
        res = self.geom_data.distanceResults
        d = np.array([res[int(k)].min_distance - self.offset[k]
                      for k in np.flatnonzero(mask[: self._n_prim])])
        if self.cloud is not None:
            ks = np.flatnonzero(mask[self._n_prim:]) + self._n_prim
            d = np.concatenate([d, self.pair_distances(q)[ks]])
        return d

    def report(self, q: np.ndarray) -> DistanceReport:
        """``h(q)`` over all pairs with the attaining pair and nearest points."""
        if not self.pairs:
            z = np.zeros(3)
            return DistanceReport(np.inf, None, z, z, z)
        d = self.pair_distances(q)
        k = int(np.argmin(d))
        return self.pair_report(q, k, float(d[k]))

    def pair_report(self, q: np.ndarray, k: int, h: float) -> DistanceReport:
        """The nearest points of pair ``k`` as the last :meth:`pair_distances`
        at ``q`` left them (no new distance query), reported with value ``h``.

        Args:
            q: the configuration of that last :meth:`pair_distances` call.
            k: the pair's index in :attr:`pairs`.
            h: the value to report (the caller's: with or without the pair offset).

        Returns:
            The :class:`DistanceReport` of pair ``k``.
        """
        if self.is_cloud_pair(k):
            return self._cloud_report(q, k, h)
        res = self.geom_data.distanceResults[k]
        pa, pb = np.array(res.getNearestPoint1()), np.array(res.getNearestPoint2())
        return DistanceReport(h, self.pairs[k], pa, pb, np.array(res.normal))

    def h(self, q: np.ndarray) -> float:
        return self.report(q).h

    def candidate_pairs(self, d_center: np.ndarray, radius: float) -> np.ndarray:
        """Mask of the pairs that can attain the minimum somewhere in the ball."""
        spread = self._lip * radius
        return d_center - spread <= np.min(d_center + spread)

    def motion_bound(self, dQ: np.ndarray, pair_ids: np.ndarray) -> np.ndarray:
        """``Σ_j ρ_pj |Δq_j|`` (N, len(pair_ids)) for joint changes ``dQ`` (N, n):
        how far each pair's distance can move (see the module docstring)."""
        return np.abs(np.atleast_2d(dQ)) @ self._rho[pair_ids].T

    def lower_bound(self, d_center: np.ndarray, radius: float) -> float:
        """A certain lower bound of ``h`` over the whole ball (Lipschitz)."""
        if len(d_center) == 0:
            return np.inf
        return float(np.min(d_center - self._lip * radius))

    def batch(self, Q: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """``h`` at each row of ``Q`` (N, n), over the pairs in ``mask`` (all
        pairs when None). Use :meth:`candidate_pairs` for a mask that gives
        exactly the all-pairs result inside a ball."""
        if self.cloud is not None:
            return self._cloud_batch(Q, mask)
        return self._prim_batch(Q, mask)

    def _prim_batch(self, Q: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        N = Q.shape[0]
        if not self._n_prim:
            return np.full(N, np.inf)
        self._set_active(np.ones(self._n_prim, dtype=bool) if mask is None else mask)
        model, data, gm, gd = self.robot.model, self._data, self.geom_model, self.geom_data
        res = gd.distanceResults
        self._full_at = None
        QP = self.robot.to_pin(Q)
        out = np.empty(N)
        compute = pin.computeDistances
        if np.any(self.offset):
            act = np.flatnonzero(self._active)
            off = self.offset[act]
            for i in range(N):
                compute(model, data, gm, gd, QP[i])
                out[i] = min(res[int(k)].min_distance - o for k, o in zip(act, off))
            return out
        for i in range(N):
            k = compute(model, data, gm, gd, QP[i])
            out[i] = res[k].min_distance
        return out

    def batch_lazy(self, Q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                   mask: np.ndarray | None = None, cap: np.ndarray | None = None) -> np.ndarray:
        """``h`` at each row of ``Q``, exactly the all-pairs minimum, computing
        per sample only the pairs that can still attain it.

        Per sample ``i`` and pair ``p`` the bound ``LB_ip = d_p(q_c) − Σ_j
        ρ_pj |q_ij − q_cj|`` is a certain lower bound of ``d_p(q_i)``. Pairs are
        evaluated in increasing ``LB_ip``; once the smallest distance found is
        ``≤`` the next pair's bound, no remaining pair can be smaller. In a
        cluttered scene this skips most of the pairs that the ball-wide
        pruning keeps.

        ``cap`` (N,): values above which the caller does not need ``h_i``
        exactly. A sample stops as soon as no remaining pair can go below
        ``min(best, cap_i)``; the result is then exact where it is
        ``< cap_i`` and an upper bound of an ``h_i ≥ cap_i`` elsewhere. Without
        ``cap`` every result is exact. (:meth:`lazy_batch` is the same
        result, one row at a time on demand.)"""
        return self.lazy_batch(Q, q_center, d_center, mask, cap).all()

    def h_near(self, q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
               mask: np.ndarray) -> float:
        """``h(q)`` over the pairs in ``mask``, exactly (for one configuration
        near the centre: the joint-space bound orders the pairs and stops the
        loop, as :meth:`batch_lazy` does for a single row, without its
        batch set-up)."""
        cand = np.flatnonzero(mask)
        if self.cloud is not None:
            return self._cloud_h_near(q, q_center, d_center, cand)
        return self._h_near_prim(q, q_center, d_center, cand)

    def _h_near_prim(self, q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                     cand: np.ndarray, best: float = np.inf,
                     lb: np.ndarray | None = None) -> float:
        """``min(best, h(q) over the primitive pairs cand)``, exact: pairs in increasing
        joint-space bound ``lb`` (computed unless given) until it reaches the minimum."""
        if cand.size == 0:
            return float(best)
        if lb is None:
            lb = d_center[cand] - self.motion_bound(q - q_center, cand)[0]
        if float(lb.min()) >= best:
            return float(best)
        order = np.argsort(lb)
        r = self.robot
        self._full_at = None
        pin.updateGeometryPlacements(r.model, self._data, self.geom_model, self.geom_data,
                                     r.to_pin(q))
        off, dist = self.offset, pin.computeDistance
        for bound, k in zip(lb[order].tolist(), cand[order].tolist()):
            if bound >= best:
                break
            d = dist(self.geom_model, self.geom_data, k).min_distance - off[k]
            if d < best:
                best = d
        return float(best)

    def lazy_batch(self, Q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                   mask: np.ndarray | None = None, cap: np.ndarray | None = None) -> "LazyBatch":
        """The bounds of :meth:`batch_lazy` for every row of ``Q``, no row
        evaluated yet: a :class:`LazyBatch` whose rows, once evaluated, are
        bit for bit those of :meth:`batch_lazy` (same bounds, same order of
        coal calls per row)."""
        N = Q.shape[0]
        caps = np.full(N, np.inf) if cap is None else np.asarray(cap, dtype=float)
        if not self.pairs:
            return LazyBatch(self, Q, np.empty(0, dtype=int), np.full((N, 0), np.inf),
                             np.full(N, np.inf))
        cand = np.flatnonzero(self.candidate_pairs(d_center, float(np.max(
            np.linalg.norm(Q - q_center, axis=1)))) if mask is None else mask)
        cloud = None
        if self.cloud is not None:
            cloud, cand = self._cloud_bounds(Q, q_center, d_center, cand), cand[cand < self._n_prim]
        LB = d_center[cand][None, :] - self.motion_bound(Q - q_center, cand)
        if self._chain is not None and N >= self.displacement_min_rows:
            LB = np.maximum(LB, self._pair_bounds(Q, q_center, d_center, cand))
        return LazyBatch(self, Q, cand, LB, caps, cloud)

    def evaluate_rows(self, QP: np.ndarray, LB: np.ndarray, pair_ids: np.ndarray,
                      caps: np.ndarray) -> np.ndarray:
        """The per-row loop of :meth:`batch_lazy` (what :class:`~.lazy.LazyBatch` asks).

        Pairs are visited in increasing bound, and a row stops once the next
        bound is at or above ``min(best, caps[i])``.

        Args:
            QP: pinocchio configurations, one per row.
            LB: row ``i``'s lower bounds of the pairs, in ``LB[i]``.
            pair_ids: the pairs (indices of :attr:`pairs`) the bounds are of.
            caps: per row, the value above which only "at least the cap" is needed.

        Returns:
            Per row, the smallest distance over the pairs (exact where below its cap).
        """
        order = np.argsort(LB, axis=1)
        LBs = np.take_along_axis(LB, order, axis=1).tolist()
        ids = pair_ids[order].tolist()
        model, data, gm, gd = self.robot.model, self._data, self.geom_model, self.geom_data
        place, dist = pin.updateGeometryPlacements, pin.computeDistance
        self._full_at = None
        off = self.offset.tolist()
        out = np.empty(len(QP))
        for row, stop in enumerate(caps.tolist()):
            best = np.inf
            place(model, data, gm, gd, QP[row])
            for lb, k in zip(LBs[row], ids[row]):
                if lb >= best or lb >= stop:
                    break
                d = dist(gm, gd, k).min_distance - off[k]
                if d < best:
                    best = d
            # best ≥ stop: only h_i ≥ cap_i is known (the first pair is always
            # evaluated here, its bound being below the cap).
            out[row] = best
        return out

    #: batch_lazy computes the motion bounds from this many rows on (for one
    #: or two configurations the batched kinematics cost more than they save).
    displacement_min_rows = 16
    #: Pairs closer than this at the centre (m) get the isotropic bound only:
    #: their contact normal is not a reliable separating direction.
    separation_min = 1e-4
    #: Kept below the directional bound (m): coal's distance and normal are
    #: converged to ~1e-6, and along a slightly wrong normal the gap is smaller.
    normal_slack = 1e-6

    def _pair_bounds(self, Q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                     pair_ids: np.ndarray) -> np.ndarray:
        """(N, len(pair_ids)) certain lower bounds of ``d_p(q_i)`` (less the
        offsets) from how the pair's bodies actually move (batched
        kinematics, :class:`~cbf_filter.core.robot.kinematics.BodyMotion`).

        For convex sets the signed distance is the largest gap along any unit
        direction, ``d(A, B) = max_u [min_{a∈A} u·a − max_{b∈B} u·b]``, so the
        gap along the centre's contact normal ``u`` (from B to A) bounds it
        from below at every sample, and it shifts by at least the bodies'
        :meth:`~cbf_filter.core.robot.kinematics.BodyMotion.support_shift`::

            d_p(q_i) ≥ d_p(q_c) + s_A(u) + s_B(−u) − slack

        A sample that moves the wrist away from one board gets a bound above
        that board's centre distance, and the pair is not evaluated at all
        (window scene: 0.8 coal calls per sample, against 3.6 with the
        joint-space bound ``Σ_j ρ_pj |Δq_j|``). Pairs in contact at the centre
        (no reliable normal) and pairs with a non-convex (exact mesh) body
        get ``d_p(q_c) − δ_A − δ_B`` with ``δ`` the largest point
        displacement of the body."""
        r = self.robot
        c = self._layout_cache  # (kinematics.pair_columns changes with the candidate pairs only)
        if c is None or c[0] != pair_ids.tobytes() or c[1] is not self.pairs:
            ids = [int(k) for k in pair_ids]
            c = self._layout_cache = (pair_ids.tobytes(), self.pairs, ids,
                                      *pair_columns([self.pairs[k] for k in ids], r.bodies))
        ids, moving, columns = c[2:]
        m = len(ids)
        # Contact normals at the centre (coal's normal points from a to b), of
        # the candidate pairs only: read off the tick's pair_distances when its
        # results are still those at q_center (the same coal call made them),
        # else recomputed.
        qc = r.to_pin(q_center)
        if self._full_at is not None and np.array_equal(self._full_at, qc):
            result = self._results().__getitem__
        else:
            self._full_at = None
            pin.updateGeometryPlacements(r.model, self._data, self.geom_model, self.geom_data, qc)
            result = partial(pin.computeDistance, self.geom_model, self.geom_data)
        U = np.zeros((m, 3))
        sep = np.zeros(m, dtype=bool)
        convex, smin = self._convex, self.separation_min
        for j, k in enumerate(ids):
            res = result(k)
            if res.min_distance > smin and convex[k]:
                U[j] = -np.asarray(res.normal)
                sep[j] = True
        LB = np.repeat((d_center[ids] - np.where(sep, self.normal_slack, 0.0))[:, None],
                       Q.shape[0], axis=1)
        if not moving:
            return LB.T
        assert self._chain is not None  # (lazy_batch calls this only with a chain)
        motions = self._chain.body_motion(Q, q_center, [r.bodies[b] for b in moving])
        for mo, sides in zip(motions, columns):
            iso = None
            for sign, cols in sides:
                directional = cols[sep[cols]]
                if directional.size:
                    LB[directional] += mo.support_shift(sign * U[directional])
                isotropic = cols[~sep[cols]]
                if isotropic.size:
                    iso = mo.displacement() if iso is None else iso
                    LB[isotropic] -= iso
        return LB.T

    def batch_brute_force(self, Q: np.ndarray) -> np.ndarray:
        """Reference: all pairs, one configuration at a time (for tests)."""
        return np.array([np.min(self.pair_distances(q)) if self.pairs else np.inf for q in Q])

    def pair_gradients(self, q: np.ndarray,
                       pair_ids: Sequence[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and joint-space gradients ``∇d_p(q)`` of the given pairs
        (ref. [8]'s linearisation): ``∇d = nᵀ (J_b(p_b) − J_a(p_a))`` with
        ``n`` the unit normal from a to b and ``J`` the point Jacobians."""
        r = self.robot
        qp = r.to_pin(q)
        self._full_at = None
        # Only the requested pairs (a few of ~130): placements once, then one
        # distance call each (9× cheaper than all pairs in the window scene).
        pin.updateGeometryPlacements(r.model, self._data, self.geom_model, self.geom_data, qp)
        pin.computeJointJacobians(r.model, self._data, qp)
        dists = np.empty(len(pair_ids))
        grads = np.zeros((len(pair_ids), r.n))
        for row, k in enumerate(int(i) for i in pair_ids):
            if k >= self._n_prim:
                dists[row], grads[row] = self._cloud_gradient(q, k)
                continue
            p = self.pairs[k]
            res = pin.computeDistance(self.geom_model, self.geom_data, k)
            dists[row] = res.min_distance - self.offset[k]
            nrm = np.array(res.normal)
            grads[row] -= nrm @ self._point_jacobian(p.body_a, np.array(res.getNearestPoint1()))
            if p.kind == "self":
                grads[row] += nrm @ self._point_jacobian(p.body_b, np.array(res.getNearestPoint2()))
        return dists, grads

    def _point_jacobian(self, body: int, point: np.ndarray) -> np.ndarray:
        """(3, n) Jacobian of a world point fixed to ``body``. From the world-
        frame joint Jacobian of the body's joint (columns ``[v_j; ω_j]`` about
        the world origin, zero for joints downstream of the body):
        ``J_p = v + ω × p`` per column."""
        r = self.robot
        k = r.bodies[body].joint
        if k < 0:
            return np.zeros((3, r.n))
        J6 = pin.getJointJacobian(r.model, self._data, r.joint_ids[k], pin.ReferenceFrame.WORLD)[:, r.idx_v]
        wx, wy, wz = J6[3], J6[4], J6[5]
        px, py, pz = (float(c) for c in point)
        # ω × p written out (np.cross costs ~15 µs of overhead for a 3-vector)
        return np.array([J6[0] + wy * pz - wz * py, J6[1] + wz * px - wx * pz,
                         J6[2] + wx * py - wy * px])
