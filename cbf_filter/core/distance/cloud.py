"""The cloud's pairs of :class:`~cbf_filter.core.distance.model.DistanceModel`.

With :meth:`CloudPairsMixin.set_cloud` the model's pairs are the primitive
pairs ``0 … P−1`` (coal, as before) followed by one pair per moving body
``P … P+B−1`` (kind ``'cloud'``, ``name_b == 'cloud'``): every array indexed
by pair (``pairs``, ``_lip``, ``_rho``, ``offset``, ``d_center``, masks) has
``P + B`` entries, so everything built on the pairs — the ball-wide pruning
(``candidate_pairs``, ``lower_bound``), the per-sample bounds
(``motion_bound``), the lazy batch, ``h_near`` (the sampled method's exact
end-point and chord checks), the report, ``pair_gradients`` (linearised
method, recovery, the contact basis, the penetration check) and the deadline
command — sees the cloud with no change of its own. The cloud pairs'
offset is the cloud's margin ``v · (age + T)``, set per tick
(:meth:`set_cloud_margin`). Without a cloud nothing of this runs and the
model is what it was (same pairs, same arrays, same calls).

The values themselves come from :class:`~cbf_filter.core.distance.cloud_pairs.CloudPairs`
(see there: exact at one configuration, ``max(cover, Lipschitz bound)`` at
the samples, both lower bounds of the true distance to the measured points).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .pair import DistanceReport, Pair

if TYPE_CHECKING:
    from .cloud_pairs import CloudPairs, CloudPairSet
    from ..robot.model import Robot


class CloudPairsMixin:
    """Cloud pairs for ``DistanceModel`` (which sets ``cloud`` and ``_n_prim``)."""

    cloud: CloudPairs | None = None
    _n_prim: int = 0  # primitive pairs (the first in every per-pair array)
    # What the host (DistanceModel) provides; declared here for the type checker.
    robot: Robot
    pairs: list[Pair]
    _lip: np.ndarray
    _rho: np.ndarray
    offset: np.ndarray

    if TYPE_CHECKING:
        def _prim_batch(self, Q: np.ndarray, mask: np.ndarray | None) -> np.ndarray: ...

        def motion_bound(self, dQ: np.ndarray, pair_ids: np.ndarray) -> np.ndarray: ...

        def _h_near_prim(self, q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                         cand: np.ndarray, best: float = np.inf,
                         lb: np.ndarray | None = None) -> float: ...

        def _point_jacobian(self, body: int, point: np.ndarray) -> np.ndarray: ...

    def _pairs(self) -> CloudPairs:
        """The cloud, for the queries (called only with one set)."""
        assert self.cloud is not None, "cloud query without a cloud"
        return self.cloud

    def set_cloud(self, cloud) -> None:
        """Use ``cloud`` (a :class:`~cbf_filter.core.distance.cloud_pairs.CloudPairs`)
        as one more pair per moving body, or remove it (None: the model is then
        exactly the primitive one again). Cheap when only the cloud changes
        (the pairs stay; a new cloud every camera frame)."""
        P = self._n_prim
        if cloud is None:
            if self.cloud is not None:
                self.cloud = None
                self.pairs = self.pairs[:P]
                self._lip, self._rho = self._lip[:P].copy(), self._rho[:P].copy()
                self.offset = self.offset[:P].copy()
            return
        same = self.cloud is not None and np.array_equal(self.cloud.body, cloud.body)
        self.cloud = cloud
        if same:
            return
        bodies = self.robot.bodies
        extra = [Pair("cloud", bodies[b].link, "cloud", int(b), j,
                      float(np.linalg.norm(bodies[b].reach))) for j, b in enumerate(cloud.body)]
        self.pairs = self.pairs[:P] + extra
        self._lip = np.concatenate([self._lip[:P], [p.lipschitz for p in extra]])
        self._rho = np.vstack([self._rho[:P], [bodies[b].reach for b in cloud.body]])
        self.offset = np.concatenate([self.offset[:P], np.zeros(len(extra))])

    def set_cloud_margin(self, margin: float) -> None:
        """The clearance kept against the cloud (m, ≥ 0): its pairs' offset."""
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"cloud margin {margin}: must be a finite number >= 0")
        self.offset = self.offset.copy()
        self.offset[self._n_prim:] = margin

    @property
    def cloud_margin(self) -> float:
        return float(self.offset[self._n_prim]) if self.cloud is not None and len(self.cloud) else 0.0

    def is_cloud_pair(self, k: int) -> bool:
        return self.cloud is not None and k >= self._n_prim

    # ----------------------------------------------------------- queries
    def _cloud_batch(self, Q: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
        """``batch`` with the cloud: the primitive minimum and the cover bounds."""
        P = self._n_prim
        m = np.ones(len(self.pairs), dtype=bool) if mask is None else np.asarray(mask)
        out = self._prim_batch(Q, m) if m[:P].any() else np.full(len(Q), np.inf)
        js = np.flatnonzero(m[P:])
        if js.size:
            out = np.minimum(out, (self._pairs().batch(Q, js) - self.cloud_margin).min(axis=1))
        return out

    def _cloud_bounds(self, Q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                      cand: np.ndarray) -> tuple[CloudPairSet, np.ndarray]:
        """The lazy batch's cloud part: the candidate cloud pairs (cloud
        indices, with the batch's hull bounds) and their bounds
        ``d_b(q_c) − Σ_j ρ_bj |Δq_j|`` (N, ·)."""
        ks = cand[cand >= self._n_prim]
        LB = d_center[ks][None, :] - self.motion_bound(Q - q_center, ks)
        # the hulls' directional bound: a sample moving away needs no query
        js, hull = self._pairs().sample_bounds(Q, q_center, ks - self._n_prim)
        if hull is not None:
            LB = np.maximum(LB, hull - self.cloud_margin)
        return js, LB

    def cloud_rows(self, Q: np.ndarray, js: CloudPairSet, LB: np.ndarray,
                   caps: np.ndarray, batch_rows: np.ndarray) -> np.ndarray:
        """The cloud's part of the lazy batch's rows (what :class:`~.lazy.LazyBatch` asks).

        Args:
            Q: the rows' samples (joint space, one per row).
            js: the candidate cloud pairs (:meth:`_cloud_bounds`).
            LB: the rows' lower bounds of those pairs.
            caps: per row, the value above which only "at least the cap" is needed.
            batch_rows: the rows' indices in the batch.

        Returns:
            Per row, the smallest cloud-pair distance less the cloud margin
            (exact where below its cap).
        """
        return self._pairs().rows_min(Q, LB, js, caps, self.cloud_margin, batch_rows)

    def _cloud_h_near(self, q: np.ndarray, q_center: np.ndarray, d_center: np.ndarray,
                      cand: np.ndarray) -> float:
        """``h_near`` with the cloud: the exact minimum over the primitive and
        the cloud pairs, the group with the lower bound first and the other
        only where its bounds are below that group's minimum (the cloud
        usually decides the step checks near what the camera sees: the
        primitive pairs then cost no placement and no coal call)."""
        P = self._n_prim
        is_prim = cand < P
        lb_all = d_center[cand] - self.motion_bound(q - q_center, cand)[0]
        prim, ks, lb_prim, lb = cand[is_prim], cand[~is_prim], lb_all[is_prim], lb_all[~is_prim]
        if ks.size == 0:
            return self._h_near_prim(q, q_center, d_center, prim, lb=lb_prim)
        m, low = self.cloud_margin, float(lb.min())
        if prim.size and float(lb_prim.min()) <= low:
            best = self._h_near_prim(q, q_center, d_center, prim, lb=lb_prim)
            if low < best:
                best = min(best, self._pairs().near(q, ks - P, lb + m, best + m) - m)
            return float(best)
        best = self._pairs().near(q, ks - P, lb + m, math.inf) - m
        return float(self._h_near_prim(q, q_center, d_center, prim, best, lb_prim))

    def _cloud_report(self, q: np.ndarray, k: int, h: float) -> DistanceReport:
        """The report of cloud pair ``k`` (its witness points) with value ``h``."""
        _, pa, pb, nrm = self._pairs().witness(q, k - self._n_prim)
        return DistanceReport(h, self.pairs[k], pa, pb, nrm)

    def _cloud_gradient(self, q: np.ndarray, k: int) -> tuple[float, np.ndarray]:
        """Distance (less the margin) and ``∇d = −nᵀ J_b(p_b)`` of cloud pair
        ``k`` (the cloud does not move); needs the joint Jacobians at ``q``."""
        d, pa, _, nrm = self._pairs().witness(q, k - self._n_prim)
        if not math.isfinite(d):
            return d, np.zeros(self.robot.n)
        return d - float(self.offset[k]), -(nrm @ self._point_jacobian(self.pairs[k].body_a, pa))
