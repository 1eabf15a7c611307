"""``sampled_cbf``, the paper's method (Algorithm 1 + SCB-QP): sample ``h`` in
the reachable ball, build a quadratic barrier with SCSOS-CBF
(:mod:`.construction`), solve the QP, verify the step's end point exactly
(rebuilding with it as a sample when it falls short). One class behind the
:class:`~.api.Method` protocol; :mod:`.registry` registers it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .basis import aligned_basis, contact_basis
from .config import FilterConfig, barrier_gamma
from .construction import (BallFrame, BarrierBuilder, ConstructionConfig, ConstructionResult,
                           QuadraticBarrier, Samples)
from ..distance.model import DistanceModel
from .api import MethodOutput, TickInput
from .qp import ExactBarrierQP, LinearQP
from .reuse import BarrierKeeper
from .risk import a_posteriori_bound
from .sampling import BallSampler

if TYPE_CHECKING:
    from ..distance.lazy import LazyBatch


@dataclass(frozen=True)
class SampledOptions:
    """How :class:`SampledCBF` shapes, solves and verifies its barrier (the
    ``FilterConfig`` fields of the same names; ``qp_tolerance`` is its
    ``solver_tolerance``, ``contacts`` the closest pairs read)."""

    barrier_form: str = "exact"  # exact (SOCP, Clarabel) | linear (OSQP)
    h_scale: float = 0.0  # ℓ (m); 0 = automatic
    qp_tolerance: float = 1e-8
    verify_rounds: int = 3
    verify_fraction: float = 0.9
    basis: str = "contacts"
    contacts: int = 3
    objective: str = "nominal"
    reuse_barrier: bool = True  # try the previous barrier first (.reuse)
    barrier_deceleration: float = 0.0  # m/s² (config.barrier_gamma)


@dataclass
class _Rounds:
    """One constructed tick's program as its rounds see it: the rows (the
    samples, then each violated end point), which are exact, the shaping and
    the rows a rebuild loads first. A round that adds an end point rebinds
    ``Y``, ``h_hat``, ``U`` and ``initial``; ``known`` stays the samples'."""

    Y: np.ndarray  # unit-ball points of the rows
    h_hat: np.ndarray  # their normalised clearances (a lower bound where not known)
    known: np.ndarray  # (N,): which samples' h_hat are exact
    U: np.ndarray | None  # (16c) inputs per row (cbf_rows), else None
    ell: float  # ℓ
    h_c: float  # the state's clearance (m)
    target: np.ndarray | None
    basis: np.ndarray | None
    initial: tuple | None = None


class SampledCBF:
    """Paper method. ``h_scale`` ℓ normalises clearances (0 = automatic:
    the largest change of any pair distance across the ball, ``r·max L_p``)."""

    name: ClassVar[str] = "sampled_cbf"

    @classmethod
    def from_config(cls, distance: DistanceModel, config: FilterConfig, samples: int) -> SampledCBF:
        c = config
        cc = ConstructionConfig(structure=c.structure, tolerance=c.solver_tolerance,
                                cbf_rows=c.cbf_rows, kappa_dt=c.gamma)
        options = SampledOptions(c.barrier_form, c.h_scale, c.solver_tolerance,
                                 verify_rounds=c.verify_rounds,
                                 verify_fraction=c.verify_fraction, basis=c.basis,
                                 objective=c.objective, reuse_barrier=c.reuse_barrier,
                                 barrier_deceleration=c.barrier_deceleration)
        return cls(distance, samples, c.beta, c.kappa, c.seed, cc, options)

    def __init__(self, distance: DistanceModel, samples: int, beta: float, kappa: float,
                 seed: int, construction: ConstructionConfig,
                 options: SampledOptions | None = None) -> None:
        """The method over ``distance`` with ``samples`` samples a tick.

        Args:
            distance: the filter's distance model (shared).
            samples: ``N`` per tick.
            beta: the confidence parameter β of the a-posteriori bound.
            kappa: the CBF gain κ (1/s).
            seed: the sampler's seed.
            construction: the SCSOS-CBF program's options.
            options: the rest (:class:`SampledOptions`; default: its defaults).
        """
        o = options or SampledOptions()
        n = distance.robot.n
        self.distance, self.samples, self.beta, self.kappa = distance, samples, beta, kappa
        self.h_scale, self.barrier_form, self.basis = o.h_scale, o.barrier_form, o.basis
        self.verify_rounds, self.verify_fraction = o.verify_rounds, o.verify_fraction
        self.objective, self.contacts = o.objective, o.contacts
        self.reuse_barrier, self.barrier_deceleration = o.reuse_barrier, o.barrier_deceleration
        self.sampler = BallSampler(n, seed)
        self.builder = BarrierBuilder(n, construction)
        self.exact_qp = ExactBarrierQP(n, o.qp_tolerance)
        self.linear_qp = LinearQP(n, 1)
        self.keeper = BarrierKeeper(construction.epsilon)
        # Eq. (19) costs ~2 ms per new (N, k); fill the cache off the hot path
        # for every support count the program can have (≤ its variable count).
        for k in range(min(samples, self.builder.m + 1)):
            a_posteriori_bound(samples, k, beta)

    def scale_for(self, radius: float) -> float:
        if self.h_scale > 0:
            return self.h_scale
        lip = self.distance.lipschitz
        return float(radius * (lip.max() if lip.size else 1.0)) or 1e-3

    def compute(self, tick: TickInput) -> MethodOutput:
        dm = self.distance
        t0 = time.perf_counter()
        lower = dm.lower_bound(tick.d_center, tick.radius)
        h_c = float(np.min(tick.d_center)) if tick.d_center.size else math.inf
        if lower >= tick.margin:
            # Certain for the whole ball (Lipschitz bound): no sample needed.
            return MethodOutput(np.clip(tick.u_nom, tick.lo, tick.hi), "fast", "ball clear (bound)",
                                min_sample_h=lower, times={"sampling": (time.perf_counter() - t0) * 1e3})
        Y, ell, cand, lazy = self._sample(tick)
        hmin = float(min(lazy.minimum(), h_c))
        t1 = time.perf_counter()
        times = {"sampling": (t1 - t0) * 1e3}
        y_end: np.ndarray | None  # the nominal's end point, when it became a sample
        if hmin >= tick.margin:
            u = np.clip(tick.u_nom, tick.lo, tick.hi)
            h_end, y_end = self._check_step(tick, cand, h_c, u)
            if h_end >= tick.margin:
                return MethodOutput(u, "fast", "all samples clear", min_sample_h=hmin,
                                    samples=self.samples, times=times, end_h=h_end)
            # The nominal's own step falls between the samples into the
            # margin: that point is a sample too, and the barrier is built.
            Y = np.vstack([Y, y_end[None, :]])
            hmin = h_end
        else:
            y_end, h_end = None, math.nan
        # ĥ of every row: exact where known, a lower bound elsewhere
        # (refine() replaces it by the exact value; rows past the samples,
        # the end points added below, are always exact).
        known = np.append(lazy.known, True) if y_end is not None else lazy.known.copy()
        h = np.append(lazy.value, h_end) if y_end is not None else lazy.value.copy()
        if tick.late():
            return MethodOutput(None, "deadline", times=times)
        U = None
        if self.builder.cfg.cbf_rows:
            U = np.tile(tick.u_nom * tick.horizon / tick.radius, (len(Y), 1))
        h_hat = (h - tick.margin) / ell
        basis, normals, away = self._contacts(tick, cand, h_c, ell)
        if not known.all() and self._needs_every_sample(tick, h_c, basis, away):
            h_hat[: len(lazy)] = (lazy.all() - tick.margin) / ell
            known[:] = True
        target = self._target(tick, Y, h_hat, h_c, normals, away)
        rounds = _Rounds(Y, h_hat, known, U, ell, h_c, target, basis)
        t_keep = time.perf_counter()
        kept = self._keep(tick, rounds, cand, lazy)
        times["reuse"] = (time.perf_counter() - t_keep) * 1e3
        if kept is not None:
            kept.min_sample_h, kept.times = hmin, times
            return kept
        out = self._construct(tick, rounds, cand, lazy, hmin, times)
        if out.path in ("constructed", "failed"):  # (not 'deadline': a replay never gets there)
            self.keeper.last = out.barrier if out.path == "constructed" else None
        return out

    def _keep(self, tick: TickInput, p: _Rounds, cand: np.ndarray, lazy: LazyBatch
              ) -> MethodOutput | None:
        """The previous barrier, ``d`` refitted to this tick's rows
        (:class:`~.reuse.BarrierKeeper`), when the state is inside it, it
        passes the nominal unchanged (the QP's shortcut: no new barrier could
        come closer to it) and the step's end point verifies; else None (the
        tick builds). Outside the margin only (inside it the barrier must
        reach the way out). Support 1: only ``d`` is fitted to these samples."""
        if not self.reuse_barrier or self.keeper.last is None or p.h_c < tick.margin \
                or p.U is not None or self.barrier_form != "exact":
            return None

        def refine(idx: np.ndarray) -> np.ndarray:
            # Not written into p: the construction that may follow starts from the
            # same rows as one that never tried (a replay without this barrier
            # builds the same); the lazy batch keeps the values it computed.
            return (lazy.ensure(idx) - tick.margin) / p.ell

        # The exact QP's shortcut (ExactBarrierQP.solve): clip(u_nom) is the
        # optimum when it meets the barrier row.
        u = np.clip(tick.u_nom, tick.lo, tick.hi)
        alpha = tick.horizon / tick.radius

        def passes(H: np.ndarray, g: np.ndarray, d: float) -> bool:
            gamma = self.barrier_gamma(tick.horizon, d * p.ell)
            return ExactBarrierQP.meets_row(u, H, g, d, alpha, gamma)

        known = np.append(p.known, [True] * (len(p.Y) - len(p.known)))
        fit = self.keeper.offer(tick.q, tick.radius, p.ell, p.Y, p.h_hat.copy(), known,
                                (p.h_c - tick.margin) / p.ell, refine, passes)
        if fit is None:
            return None
        if tick.late():
            return MethodOutput(None, "deadline")
        h_end, _ = self._check_step(tick, cand, p.h_c, u)
        if h_end < self.verify_fraction * tick.margin:
            return None
        B = QuadraticBarrier(fit.H, fit.g, fit.d, tick.q.copy(), tick.radius, p.ell)
        offered, self.keeper.last = self.keeper.last, B
        return MethodOutput(u, "constructed", "barrier kept (d refitted)", barrier=B,
                            barrier_value=float(B.value(tick.q)), samples=self.samples,
                            support=1, kept=True, kept_from=offered, end_h=h_end,
                            risk_bound=a_posteriori_bound(self.samples, 1, self.beta))

    def _sample(self, tick: TickInput) -> tuple[np.ndarray, float, np.ndarray, LazyBatch]:
        """The ``N`` unit samples ``y`` (``q = q_c + r·y``), the scale ``ℓ``
        of ĥ, the candidate pairs and the samples' lazy clearances."""
        dm = self.distance
        Y = self.sampler.unit(self.samples, tick.t)
        Q = tick.q + tick.radius * Y
        ell = self.scale_for(tick.radius)
        # Any feasible barrier has b(y) ≤ σ(1 − ‖y‖²) ≤ (1 − ‖y‖²)/√n (S-procedure,
        # σ ≤ λmin(−H) ≤ ‖H‖_F/√n): a sample whose clearance exceeds this cap
        # cannot constrain the program, so its h need not be exact.
        cap = tick.margin + ell * (1.0 - np.einsum("ij,ij->i", Y, Y)) / np.sqrt(Y.shape[1])
        cand = dm.candidate_pairs(tick.d_center, tick.radius)
        # Per-sample bounds now, exact clearances only where a decision needs
        # them (the smallest here, the rows the construction loads or finds
        # violated): each is what batch_lazy would return for that sample.
        lazy = dm.lazy_batch(Q, tick.q, tick.d_center, cand, cap)
        if not self.lazy_rows:
            lazy.all()
        return Y, ell, cand, lazy

    def _contacts(self, tick: TickInput, cand: np.ndarray, h_c: float, ell: float
                  ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
        """``(basis, normals, away)`` from the closest candidate pairs: B's flat
        axes (structure 'aligned'), the joint-space normals B must respect and,
        inside the margin, the direction away from the contacts."""
        basis, normals, away = None, np.zeros((0, len(tick.q))), None
        if self.basis == "contacts" or self.objective == "nominal" or h_c < tick.margin:
            ids = np.flatnonzero(cand)
            ids = ids[np.argsort(tick.d_center[ids])][: self.contacts]
            if ids.size:
                d_ids, G = self.distance.pair_gradients(tick.q, ids)
                normals = G[d_ids < tick.margin + 0.5 * ell]  # the pairs B must respect
                if self.basis == "contacts" and self.builder.cfg.structure == "aligned":
                    # The flat axes of B along the joint-space normals of the
                    # closest pairs (see basis.contact_basis).
                    basis = contact_basis(G)
                if h_c < tick.margin and self.away_from == "contacts":
                    away = self.contact_away(d_ids, G, ell)
        return basis, normals, away

    def _construct(self, tick: TickInput, p: _Rounds, cand: np.ndarray, lazy: LazyBatch,
                   hmin: float, times: dict) -> MethodOutput:
        """Build B, solve the QP and verify its end point; a violated end point
        becomes a row and B is rebuilt (up to ``verify_rounds`` times), then
        the step is shortened (:meth:`_shorten`)."""
        h_c, known = p.h_c, p.known
        h_c_hat = (h_c - tick.margin) / p.ell
        frame = BallFrame(tick.q, tick.radius, p.ell)

        def refine(idx: np.ndarray) -> np.ndarray:
            # Writes into the current round's ĥ (p.h_hat is read at the call).
            vals = (lazy.ensure(idx) - tick.margin) / p.ell
            p.h_hat[idx] = vals
            known[idx] = True
            return vals

        accept = self.verify_fraction * tick.margin
        out = MethodOutput(None, "failed", min_sample_h=hmin, samples=self.samples, times=times)
        times["construction"] = times["qp"] = times["verify"] = 0.0
        for rnd in range(self.verify_rounds + 1):
            if rnd and tick.late():
                return MethodOutput(None, "deadline", times=times)
            t1 = time.perf_counter()
            exact = np.append(known, [True] * (len(p.Y) - len(known)))
            res = self.builder.build(Samples(p.Y, p.h_hat, h_c_hat, p.U, refine, exact), frame,
                                     p.target, p.basis, p.initial)
            t2 = time.perf_counter()
            times["construction"] += (t2 - t1) * 1e3
            out.construction = res
            if not res.ok:
                out.reason = f"construction: {res.status}"
                return out
            B = res.barrier
            assert B is not None  # (res.ok)
            out.barrier, out.barrier_value, out.support = B, float(B.value(tick.q)), res.support
            out.risk_bound = a_posteriori_bound(self.samples, res.support, self.beta)
            if tick.late():
                return MethodOutput(None, "deadline", times=times)
            qp = self._solve_qp(B, tick)
            t3 = time.perf_counter()
            times["qp"] += (t3 - t2) * 1e3
            if not qp.ok:
                out.reason = f"qp: {qp.status}"
                return out
            # Verify the end point. The QP drives q' to the edge of B in the
            # nominal's direction, which is exactly where B is least supported
            # by samples (the scenario bound holds for a random point, not for
            # the optimiser's choice). One exact distance query at q' tells;
            # a violated q' becomes a sample of its own and B is rebuilt.
            h_end, y_end = self._check_step(tick, cand, h_c, qp.u)
            times["verify"] += (time.perf_counter() - t3) * 1e3
            out.end_h, out.verify_rounds = h_end, rnd
            if h_end >= accept:
                break
            if rnd == self.verify_rounds:
                return self._shorten(tick, cand, h_c, qp.u, h_end, accept, out, rnd, times)
            # (p.h_hat is rebound here: refine writes into the new rows.)
            self._with_end_row(tick, p, y_end, h_end, accept, res)
        out.u, out.path = qp.u, "constructed"
        out.reason = "barrier active" if out.verify_rounds == 0 else \
            f"barrier active ({out.verify_rounds} rebuilds)"
        return out

    def _with_end_row(self, tick: TickInput, p: _Rounds, y_end: np.ndarray, h_end: float,
                      accept: float, res: ConstructionResult) -> None:
        """The violated end point ``y_end`` as one more row of ``p``, and the
        rows a rebuild loads first (``p.initial``)."""
        p.Y = np.vstack([p.Y, y_end[None, :]])
        # The new row's value, lowered by the shortfall times
        # rebuild_overshoot (a lower value only shrinks B: still b ≤ h − margin);
        # not inside the margin, where B must still reach out of it.
        short = self.rebuild_overshoot * max(0.0, accept - h_end) if p.h_c >= tick.margin else 0.0
        p.h_hat = np.append(p.h_hat, (h_end - tick.margin - short) / p.ell)
        if p.U is not None:
            p.U = np.vstack([p.U, p.U[:1]])
        # Rebuild from the rows that bound the last solve, plus the new
        # row (its index in the program is len(Y)): usually one round.
        if p.U is None:
            p.initial = (res.binding if self.rebuild_from == "binding" else res.active) + (len(p.Y),)

    def _shorten(self, tick: TickInput, cand: np.ndarray, h_c: float, u: np.ndarray,
                 h_end: float, accept: float, out: MethodOutput, rnd: int,
                 times: dict) -> MethodOutput:
        """Still short after the last rebuild: shorten the step along the same
        direction until its end point is no closer than the state is now (or
        than the acceptance level, whichever is lower). A shorter step keeps
        the barrier condition only while the state is in B (b concave):
        ``b(q + λuT) ≥ λ b(q + uT) + (1 − λ) b(q)``."""
        need = min(h_c, accept)
        lam = 1.0  # (h_end at λ = 1 is known)
        if h_end < need and out.barrier_value >= 0.0:
            t4 = time.perf_counter()
            for lam in (0.5, 0.25, 0.125):
                h_end, _ = self._check_step(tick, cand, h_c, lam * u)
                if h_end >= need:
                    break
            times["verify"] += (time.perf_counter() - t4) * 1e3
        out.end_h = h_end
        if h_end < need:
            out.reason = (f"verification: end point {h_end * 1e3:.2f} mm < "
                          f"{need * 1e3:.2f} mm after {rnd} rebuilds")
            return out
        out.u, out.path = lam * u, "constructed"
        out.reason = f"barrier active ({rnd} rebuilds" + (
            f", step × {lam:g})" if lam < 1.0 else ", end point no closer than now)")
        return out

    #: Rows a rebuild loads first, with the new end point: the previous
    #: solve's binding rows (non-zero dual; 'active': every row it had
    #: loaded). The program is the same (every row is still checked and the
    #: set only grows from there); fewer rows make each rebuild's solve
    #: cheaper (docs/method.md, "Alternatives measured").
    rebuild_from = "binding"

    #: A rebuild's new row (the end point that fell short) enters with its
    #: clearance less this times the shortfall ``accept − h_end``. The next
    #: QP goes to B's edge near the same point again, and with the exact
    #: value the end point crept up by ~0.6 of the gap per round (UR5 block:
    #: −0.37, 1.05, 2.02, 2.50 mm against 2.70, then a halved step).
    rebuild_overshoot = 1.0

    #: Exact clearances only for the rows a decision needs. False: every
    #: sample evaluated right after the bounds, as before this change (the
    #: same result bit for bit; kept so that one process can measure both).
    lazy_rows = True

    #: The way out of the margin that the target aims at when the state is
    #: inside it: 'contacts' (default), the close pairs' joint-space
    #: gradients (:meth:`contact_away`), when they agree on one; 'samples',
    #: the least-squares gradient of every sample's ĥ
    #: (:func:`.basis.aligned_basis`), which needs every sample
    #: evaluated exactly (on the UR5 block half of the constructed ticks are
    #: inside the margin, and these ~370 rows cost more than the solves).
    away_from = "contacts"

    @staticmethod
    def contact_away(d: np.ndarray, G: np.ndarray, ell: float,
                     width: float = 0.2, min_norm: float = 0.5) -> np.ndarray | None:
        """The unit direction (joint space, so unit-ball coordinates too) in
        which the clearance grows, from the close pairs' distances ``d`` and
        gradients ``G`` (rows ``∇d_p(q)``): ``Σ_p w_p ∇d_p/‖∇d_p‖`` with
        ``w_p = exp(−(d_p − min d)/(width·ℓ))`` — the weights
        :func:`.basis.aligned_basis` gives the samples, on the pairs'
        exact first-order clearances instead of a fit. ``None`` when the
        weighted normals cancel (``‖Σ‖ < min_norm · Σ w``: a slot whose two
        walls push opposite ways; the caller then fits the samples) or no
        gradient is usable."""
        ng = np.linalg.norm(G, axis=1)
        ok = np.isfinite(d) & np.isfinite(ng) & (ng > 1e-12)
        if not np.any(ok):
            return None
        d, G, ng = d[ok], G[ok], ng[ok]
        w = np.exp(-(d - d.min()) / (width * ell))
        v = (w / ng) @ G
        nv = float(np.linalg.norm(v))
        if nv < min_norm * float(w.sum()):
            return None
        return v / nv

    def _needs_every_sample(self, tick: TickInput, h_c: float, basis: np.ndarray | None,
                            away: np.ndarray | None = None) -> bool:
        """Whether a stage reads every sample's ĥ, not only the rows the
        construction loads: the least-squares gradient of
        :func:`.basis.aligned_basis` (the target inside the margin
        when the contacts give no ``away`` direction, or no contact basis),
        the clear-sample target, the (16c) rows."""
        cfg = self.builder.cfg
        return ((h_c < tick.margin and away is None) or self.objective == "clear_sample"
                or cfg.cbf_rows or (cfg.structure == "aligned" and basis is None))

    #: Halvings of a step whose inside the motion bound cannot clear (≤ 2^k − 1 queries).
    segment_depth = 4

    def _check_step(self, tick: TickInput, cand: np.ndarray, h_c: float,
                    u: np.ndarray) -> tuple[float, np.ndarray]:
        """Exact check of the straight step ``q → q + uT``: ``(h, y)`` with
        ``h`` the clearance the step is credited with and ``y`` (unit-ball
        coordinates) the point that decides it.

        The end point is queried exactly. The inside of the step is covered
        by the Lipschitz bound: between two checked points ``a, b`` whose
        joints differ by ``Δ`` every candidate pair moves by at most
        ``δ = max_p Σ_j ρ_pj |Δ_j|``, so ``h ≥ (h_a + h_b − δ)/2`` on the
        chord; where that is below ``min(0, h(q))`` the chord is halved and
        its midpoint queried, up to ``segment_depth`` times. A step that
        dips into an obstacle between two clear ends (a corner the straight
        line cuts; docs/method.md, "Where this differs from the paper") is
        credited with the clearance found there (below the floor; an
        unresolved chord: 0), and that point becomes a sample like a short
        end point."""
        step = u * tick.horizon
        q_end = tick.q + step
        h_end = self._h_at(tick, cand, q_end)
        y_end = step / tick.radius
        floor = min(0.0, h_c)
        delta = float(self.distance.motion_bound(step, cand).max()) if np.any(cand) else 0.0
        stack = [(0.0, 1.0, h_c, h_end, self.segment_depth)]
        while stack:
            a, b, ha, hb, depth = stack.pop()
            if 0.5 * (ha + hb - delta * (b - a)) >= floor:
                continue  # certain: no point of this chord is below the floor
            if depth == 0:
                # Not resolved: credit the step with no clearance at the chord's middle.
                return min(h_end, 0.0), 0.5 * (a + b) * y_end
            m = 0.5 * (a + b)
            hm = self._h_at(tick, cand, tick.q + m * step)
            if hm < floor:
                return hm, m * y_end
            stack.append((a, m, ha, hm, depth - 1))
            stack.append((m, b, hm, hb, depth - 1))
        return h_end, y_end  # the inside is certain to stay above the floor

    def certify_step(self, tick: TickInput, u: np.ndarray) -> float:
        """The clearance the straight step ``q → q + uT`` is credited with by
        :meth:`_check_step` (the end point exact, the inside certain to stay
        above ``min(0, h(q))``), for a command no barrier backs (a tick out
        of time). ``u`` must lie in the tick's box (the ball's candidate
        pairs cover its step)."""
        cand = self.distance.candidate_pairs(tick.d_center, tick.radius)
        h_c = float(np.min(tick.d_center)) if tick.d_center.size else math.inf
        return self._check_step(tick, cand, h_c, u)[0]

    def _h_at(self, tick: TickInput, cand: np.ndarray, q: np.ndarray) -> float:
        """Exact clearance (less pair offsets) at one configuration in the ball."""
        return self.distance.h_near(q, tick.q, tick.d_center, cand)

    def _target(self, tick: TickInput, Y: np.ndarray, h_hat: np.ndarray, h_c: float,
                normals: np.ndarray, away: np.ndarray | None = None) -> np.ndarray | None:
        """The point ``y*`` (unit-ball coordinates) whose barrier value the
        construction maximises; ``None`` = the paper's ``d = b(0)``.

        ``objective = 'nominal'`` (default): the nominal's step ``v =
        u_nom·T/r`` with its parts into the close pairs removed (``v ← v −
        (v·n̂)n̂`` for every joint-space normal with ``v·n̂ < 0``), i.e. the way
        the nominal can still go along the walls. Near a wall ``d`` is pinned
        by the centre row at about 0, every ``(H, g)`` is then optimal and the
        solver returns a round ``B`` that the QP can only leave by backing
        off; maximising ``b`` along the wall makes ``B`` reach where the
        nominal wants to slide.

        ``objective = 'clear_sample'``: the clear sample (``h ≥ margin``)
        nearest to ``v``: where the samples show free space in the direction
        the nominal wants to go. It gets over a shelf block's top edge where
        the 'nominal' rule's removed part, mapped through the arm's Jacobian,
        drives the wrist down in front of the block; but the target then
        jumps with the tick's random samples, and so does the command
        (docs/method.md, "Alternatives measured").

        Inside the margin (every objective): plus half the ball along the way
        out: ``away`` (unit, from :meth:`contact_away`) when given, else the
        samples' least-squares gradient."""
        y = None
        if self.objective in ("nominal", "clear_sample") and np.any(tick.u_nom):
            v = np.clip(tick.u_nom, tick.lo, tick.hi) * tick.horizon / tick.radius
            if self.objective == "clear_sample":
                clear = np.flatnonzero(h_hat > 0.0)
                if clear.size:
                    v = Y[clear[np.argmin(np.linalg.norm(Y[clear] - v, axis=1))]].copy()
            else:
                for g in normals:
                    ng = float(np.linalg.norm(g))
                    if ng > 1e-12 and v @ g < 0.0:
                        v = v - (v @ g) / ng ** 2 * g
            nv = float(np.linalg.norm(v))
            y = v * (0.9 / nv) if nv > 0.9 else v
        if h_c < tick.margin:
            # Inside the margin: aim B half-way across the ball, the way the
            # clearance grows (see BarrierBuilder.build).
            way = away if away is not None else aligned_basis(Y, h_hat)[:, 0]
            y = 0.5 * way if y is None else 0.5 * y + 0.5 * way
        return y

    def barrier_gamma(self, horizon: float, b_q: float) -> float:
        """:func:`~.config.barrier_gamma` with this method's κ and ``a_h``."""
        return barrier_gamma(self.kappa, self.barrier_deceleration, horizon, b_q)

    def _solve_qp(self, B: QuadraticBarrier, tick: TickInput):
        gamma = self.barrier_gamma(tick.horizon, B.scale * B.d)
        alpha = tick.horizon / tick.radius
        if self.barrier_form == "exact":
            return self.exact_qp.solve(tick.u_nom, tick.lo, tick.hi, B.H, B.g, B.d, alpha, gamma)
        # Conservative linear row: b(v) ≥ d + gᵀv − λmax(−H) ρ², ρ ≥ ‖v‖ on the box.
        lam = float(np.linalg.eigvalsh(-B.H).max())
        rho2 = float(np.sum((alpha * np.maximum(np.abs(tick.lo), np.abs(tick.hi))) ** 2))
        G = (alpha * B.g)[None, :]
        c = np.array([lam * rho2 - gamma * B.d])
        return self.linear_qp.solve(tick.u_nom, tick.lo, tick.hi, G, c)
