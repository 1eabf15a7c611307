"""Lazy per-row evaluation of :meth:`DistanceModel.batch_lazy` (see there),
and the construction's scenario rows over such values (:class:`LazyRows`).

Split from :mod:`.model` and :mod:`..methods.construction` (one concept per file):
the bounds are computed there, the rows evaluated here on demand.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from .cloud_pairs import CloudPairSet
    from ..robot.model import Robot


class RowModel(Protocol):
    """What a :class:`LazyBatch` asks of the distance model that made it
    (:class:`~.model.DistanceModel`): a protocol, so that this module
    needs nothing of the model's module, which builds lazy batches."""

    robot: Robot

    def evaluate_rows(self, QP: np.ndarray, LB: np.ndarray, pair_ids: np.ndarray,
                      caps: np.ndarray) -> np.ndarray:
        """The primitive pairs' per-row minimum below ``caps`` (see the model)."""
        ...

    def cloud_rows(self, Q: np.ndarray, js: CloudPairSet, LB: np.ndarray,
                   caps: np.ndarray, batch_rows: np.ndarray) -> np.ndarray:
        """The cloud pairs' per-row minimum below ``caps`` (see the model)."""
        ...


class LazyBatch:
    """:meth:`DistanceModel.batch_lazy` one row at a time, on demand.

    ``value`` holds, per row, the result of ``batch_lazy`` where ``known``
    and a certain lower bound of it elsewhere: ``min_p LB_ip`` (the bound of
    every pair, so of the minimum and of any upper bound the capped loop
    returns). A row whose every bound is at or above its cap is known from
    the start (its value is the cap, as in ``batch_lazy``). The sampled
    method asks only for the rows it needs (the smallest value, the rows the
    construction loads or finds violated) and the remaining rows keep their
    bound: a row satisfied at its lower bound is satisfied at its value."""

    def __init__(self, model: RowModel, Q: np.ndarray, cand: np.ndarray,
                 LB: np.ndarray, caps: np.ndarray,
                 cloud: tuple[CloudPairSet, np.ndarray] | None = None) -> None:
        self._model, self._cand, self._LB, self._caps = model, cand, LB, caps
        self._QP = model.robot.to_pin(Q)
        lbmin = LB.min(axis=1) if LB.shape[1] else np.full(len(Q), np.inf)
        # The cloud's pairs (cloud indices, bounds (N, ·)): evaluated first per
        # row, their minimum then caps the primitive loop (see ensure).
        self._cloud, self._Q = cloud, Q
        if cloud is not None and cloud[1].shape[1]:
            lbmin = np.minimum(lbmin, cloud[1].min(axis=1))
        self.known = ~(lbmin < caps)
        self.value = np.where(self.known, caps, lbmin)
        self.evaluated = 0  # rows that needed coal calls

    def __len__(self) -> int:
        return len(self._QP)

    def ensure(self, rows: np.ndarray) -> np.ndarray:
        """Evaluate the given rows (those not known yet); their values."""
        rows = np.asarray(rows, dtype=int)
        todo = rows[~self.known[rows]]
        if todo.size:
            want = np.zeros(len(self.known), dtype=bool)  # (np.unique's sorted rows, for less)
            want[todo] = True
            todo = np.flatnonzero(want)
            if self._cloud is not None:
                self.value[todo] = self._with_cloud(todo)
            else:
                self.value[todo] = self._model.evaluate_rows(self._QP[todo], self._LB[todo],
                                                             self._cand, self._caps[todo])
            self.known[todo] = True
            self.evaluated += int(todo.size)
        return self.value[rows]

    def _with_cloud(self, rows: np.ndarray) -> np.ndarray:
        """The rows' values with the cloud: its minimum (one KD-tree query for
        all rows), then the primitive pairs only below it (exact where the
        result is below the cap, as without the cloud)."""
        assert self._cloud is not None  # (called only with a cloud)
        js, LBc = self._cloud
        caps = self._caps[rows]
        c = self._model.cloud_rows(self._Q[rows], js, LBc[rows], caps, rows)
        if self._cand.size == 0:
            return c
        # A row whose primitive bounds are all at or above min(cap, c) keeps c:
        # the primitive loop would place the robot and stop before any pair.
        stop = np.minimum(caps, c)
        go = self._LB[rows].min(axis=1) < stop
        out = c.copy()
        if go.any():
            sub = rows[go]
            out[go] = np.minimum(self._model.evaluate_rows(self._QP[sub], self._LB[sub],
                                                           self._cand, stop[go]), c[go])
        return out

    def all(self) -> np.ndarray:
        """Every row evaluated: exactly ``batch_lazy``'s result (a copy)."""
        self.ensure(np.flatnonzero(~self.known))
        return self.value.copy()

    def minimum(self) -> float:
        """The smallest value of ``batch_lazy``'s result, evaluating rows in
        increasing bound until no unevaluated bound is below the best value."""
        chunk = 4  # first the few lowest bounds, then every row still below the best
        while True:
            lo = np.flatnonzero(~self.known)
            if lo.size == 0:
                break
            best = float(self.value[self.known].min()) if self.known.any() else np.inf
            below = lo[self.value[lo] < best]
            if below.size == 0:
                break
            if below.size > chunk:
                below = below[np.argpartition(self.value[below], chunk - 1)[:chunk]]
            self.ensure(below)
            chunk = len(self.value)
        return float(self.value.min()) if len(self.value) else np.inf

    def smallest(self, offset: np.ndarray, k: int) -> None:
        """Evaluate rows until the ``k`` smallest of ``value − offset`` are
        all known (bounds only ever rise to their values, so an unevaluated
        row outside the ``k`` smallest stays outside)."""
        k = min(k, len(self.value))
        while k > 0:
            first = np.argpartition(self.value - offset, k - 1)[:k]
            missing = first[~self.known[first]]
            if missing.size == 0:
                return
            self.ensure(missing)


class LazyRows:
    """The scenario rows ``rhs[1 : N + 1]`` of :meth:`BarrierBuilder.build`
    when some are only lower bounds (``exact`` False): refined in place."""

    def __init__(self, rhs: np.ndarray, N: int, refine, exact: np.ndarray | None) -> None:
        self.rhs, self.N, self.refine = rhs, N, refine
        self.exact = np.ones(N, dtype=bool) if refine is None or exact is None \
            else np.asarray(exact, dtype=bool).copy()

    def ensure(self, idx: np.ndarray) -> np.ndarray:
        """Refine the samples ``idx`` not known yet; returns the refined ones."""
        idx = np.asarray(idx, dtype=int)
        idx = idx[(idx >= 0) & (idx < self.N)]
        want = np.zeros(self.N, dtype=bool)  # (sorted and unique, as np.unique, for less)
        want[idx[~self.exact[idx]]] = True
        todo = np.flatnonzero(want)
        if todo.size:
            vals = self.refine(todo)
            if not np.all(np.isfinite(vals)):
                raise ValueError("non-finite samples")
            self.rhs[todo + 1] = vals
            self.exact[todo] = True
        return todo

    def lowest(self, ideal: np.ndarray, k: int) -> np.ndarray:
        """Sample indices of the ``k`` lowest ``ĥ − ideal``, in increasing order
        (``np.argsort`` of the known values; bounds are refined until no
        unknown row can be among the ``k``): first the ``k`` lowest bounds,
        then at once every row whose bound is below the ``k``-th lowest known
        value (a bound only rises to its value, so no other row can enter)."""
        first = True
        while True:
            key = self.rhs[1: self.N + 1] - ideal
            order = np.argsort(key)
            if self.exact[order[:k]].all():
                return order[:k]
            if first:
                self.ensure(order[:k])
                key = self.rhs[1: self.N + 1] - ideal
                kth = np.partition(key[self.exact], k - 1)[k - 1]
                self.ensure(np.flatnonzero(~self.exact & (key <= kth)))
                first = False
            else:  # (ties only)
                self.ensure(order[:k])

    def settle(self, viol: np.ndarray, F: np.ndarray, z: np.ndarray, vtol: float) -> None:
        """Refine the rows whose bound is violated and update ``viol`` (the
        whole product again: the same bits as with every row known)."""
        if self.exact.all():
            return
        if self.ensure(np.flatnonzero(viol[1: self.N + 1] > vtol)).size:
            viol[:] = F @ z - self.rhs
