"""SCSOS-CBF (paper eq. 17): a concave quadratic barrier from SDF samples.

Local, normalised coordinates: ``y = (q − q_k)/r`` (the reachable ball is the
unit ball) and ``ĥ = (h − margin)/ℓ`` (``ℓ`` a length scale, so that
``‖H‖_F ≤ 1`` means the same in every scene). The barrier is::

    b(y) = yᵀ H y + gᵀ y + d,        H ≺ 0

(the paper's ``xᵀHx + d`` written about the current state has no gradient
there; docs/method.md, "Local coordinates and a linear term"). The program,
solved with Clarabel::

    maximise  d
    s.t.      b(y_i) ≤ ĥ_i                         every scenario (and y = 0)
              [[−H − σI, −g/2], [−gᵀ/2, σ − d]] ⪰ 0 S-procedure: B ⊆ C, i.e.
                                                  −b + σ(1 − ‖y‖²) is SOS
              σ ≥ ε                                with the LMI: H ⪯ −σI ⪯ −εI
              ‖H‖_F ≤ 1
              optionally (16c) at every sample, with a fixed input u_i:
              ∇b(y_i)·u_i/r + κ b(y_i) ≥ 0

``σ ≥ ε`` replaces the separate cone ``H ⪯ −εI`` (it implies it through the
LMI and saves one PSD cone per iteration); it restricts ``σ`` only below
``ε``. ``structure='diagonal'`` restricts ``H`` to a diagonal, which turns the
LMI into ``n`` rotated second-order cones (arrow matrix, Schur complement).
``structure='aligned'`` is diagonal in a per-tick orthonormal basis ``V``
whose first axis is the weighted least-squares gradient of ``ĥ`` over the
samples (a Householder reflection), ``H = V D Vᵀ``: the ball, ``‖H‖_F`` and
the S-procedure are rotation invariant, so it is the same cones in rotated
coordinates ``y' = Vᵀy``, and the ellipsoid can be flat along the obstacle
normal and wide along it.

Active set. Most of the ``N`` rows are slack. Solvers are set up once, one per
row count (multiples of ``slot_step``), with fixed sparsity; each tick one is loaded with
the lowest-``ĥ`` rows, solved, every row is checked, violated rows are added
and it is solved again. When no row is violated the solution is the optimum
of the program with all rows (a relaxation whose optimum is feasible for the
full program is optimal for it). Free slots hold the trivial row ``0 ≤ 1``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import clarabel
import numpy as np
from scipy import sparse

from .barrier import QuadraticBarrier
from .basis import aligned_basis
from ..distance.lazy import LazyRows
from .qp import fixed_pattern_csc

__all__ = ["BallFrame", "BarrierBuilder", "ConstructionConfig", "ConstructionResult",
           "QuadraticBarrier", "Samples"]


@dataclass
class ConstructionConfig:
    """Options of the SCSOS-CBF program (see module docstring)."""

    structure: str = "aligned"  # 'full' | 'diagonal' | 'aligned'
    epsilon: float = 1e-4  # H ⪯ −εI (normalised units)
    tolerance: float = 1e-8  # Clarabel gap/feasibility tolerance
    max_iter: int = 100
    slots: int = 64  # active-set rows prepared for at start-up (more: set up once when first needed)
    # one solver per multiple of this many rows (trivial rows are not free). 4 and 16 initial
    # rows measured 2.7-4 % less CPU a constructed tick (docs/benchmarks.md, bench.variants) but
    # move commands by up to 1e-4 rad/s, so a bag recorded with 8 and 24 would no longer
    # refilter exactly: kept at 8 and 24.
    slot_step: int = 8
    initial_rows: int = 24  # rows loaded first (lowest ĥ against the S-procedure cap)
    violation_tol: float = 1e-7  # normalised units (at least the solver tolerance is used)
    max_rounds: int = 8
    cbf_rows: bool = False  # impose (16c) at the samples
    kappa_dt: float = 1.0  # κ·dt for the (16c) rows
    support_dual_tol: float = 1e-6


@dataclass
class ConstructionResult:
    barrier: QuadraticBarrier | None
    status: str  # 'solved' or the reason it is not
    solve_ms: float
    iterations: int
    rounds: int
    support: int  # number of support (active, non-zero dual) scenario rows
    rows_used: int
    max_violation: float = 0.0
    sigma: float = math.nan
    active: tuple = ()  # the final active rows (0 = the centre row, i + 1 = sample i)
    binding: tuple = ()  # the active rows with a non-zero dual (the centre row included)

    @property
    def ok(self) -> bool:
        return self.barrier is not None


@dataclass
class Samples:
    """The scenario rows of one program (17), in the ball's unit coordinates.

    ``h_hat`` are normalised clearances ``(h − margin)/ℓ``. Where ``exact``
    is False, ``h_hat`` is only a lower bound and ``refine(idx)`` returns the
    true values of those samples (lazily known samples; None: all exact).
    """

    Y: np.ndarray  # (N, n) unit-ball coordinates
    h_hat: np.ndarray  # (N,)
    h_center_hat: float  # the current state's (y = 0)
    U: np.ndarray | None = None  # (N, n) inputs per tick (normalised) for the (16c) rows
    refine: Callable[[np.ndarray], np.ndarray] | None = None
    exact: np.ndarray | None = None  # (N,) bool


@dataclass(frozen=True)
class BallFrame:
    """Where the unit ball sits in joint space: ``q = center + radius·y``,
    clearances in units of ``scale`` (ℓ); the barrier keeps them."""

    center: np.ndarray
    radius: float
    scale: float


class _ActiveSet(NamedTuple):
    """The active-set loop's outcome; ``z`` is None when a solve failed."""

    z: np.ndarray | None
    zdual: np.ndarray | None
    status: str
    active: list
    worst: float
    rounds: int
    iterations: int


@dataclass
class _Slots:
    """One prepared Clarabel solver for a fixed number of scenario rows,
    with its reused ``A``/``b`` buffers and where the CSC data lie in ``A``."""

    slots: int
    solver: clarabel.DefaultSolver
    A: np.ndarray
    b: np.ndarray
    data_idx: np.ndarray  # A.ravel()[data_idx] = A.T[mask_T]: the CSC data of the fixed pattern


def _triu_pairs(n: int) -> list[tuple[int, int]]:
    return [(j, l) for j in range(n) for l in range(j, n)]


class BarrierBuilder:
    """Holds the Clarabel solver(s) for one dimension and structure; call
    :meth:`build` every tick."""

    def __init__(self, n: int, config: ConstructionConfig | None = None) -> None:
        self.n = n
        self.cfg = config or ConstructionConfig()
        if self.cfg.structure not in ("full", "diagonal", "aligned"):
            raise ValueError(f"construction.structure must be 'full', 'diagonal' or 'aligned', "
                             f"got {self.cfg.structure!r}")
        self._diag = self.cfg.structure != "full"
        if self.cfg.slot_step < 1 or self.cfg.slots < 1:
            raise ValueError("construction.slots and construction.slot_step must be >= 1")
        self._layout()
        self._pool: dict[int, _Slots] = {}
        step = self.cfg.slot_step
        for k in range(step, self.cfg.slots + step, step):
            self._slots_for(k)

    # ------------------------------------------------------------ structure
    def _layout(self) -> None:
        n = self.n
        if self.cfg.structure == "full":
            self.hpairs = _triu_pairs(n)
        else:
            self.hpairs = [(j, j) for j in range(n)]
        p = len(self.hpairs)
        self.ih = np.arange(p)
        self.ig = p + np.arange(n)
        self.id = p + n
        self.isig = p + n + 1
        self.m = p + n + 2 + (n if self._diag else 0)
        self.it = p + n + 2 + np.arange(n)  # diagonal only: Schur slacks
        hj = np.array([a for a, _ in self.hpairs])
        hl = np.array([b for _, b in self.hpairs])
        self._hj, self._hl = hj, hl
        self._hmult = np.where(hj == hl, 1.0, 2.0)  # yᵀHy = Σ mult·h_jl y_j y_l

    def features(self, Y: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Rows φ(y) with ``b(y) = φ(y)·z`` (N, m), written into ``out`` when given."""
        F = np.zeros((Y.shape[0], self.m)) if out is None else out
        p, n = len(self.hpairs), self.n  # (ih = 0..p−1 and ig = p..p+n−1: slices)
        if self._diag:
            np.multiply(Y, Y, out=F[:, :p])  # (= 1·y_j·y_j, the multiplier being 1)
        else:
            F[:, :p] = self._hmult * Y[:, self._hj] * Y[:, self._hl]
        F[:, p: p + n] = Y
        F[:, p + n] = 1.0
        if out is not None:
            F[:, p + n + 1:] = 0.0
        return F

    def cbf_features(self, Y: np.ndarray, U: np.ndarray, kappa_dt: float) -> np.ndarray:
        """Rows ψ with ``ψ·z ≤ 0`` ⇔ (16c): ``(2Hy + g)·v + γ b(y) ≥ 0`` where
        ``v = u·dt/r`` (the input in normalised units per tick) and ``γ = κ dt``."""
        hj, hl = self._hj, self._hl
        Fh = 2.0 * np.where(hj == hl, Y[:, hj] * U[:, hj], Y[:, hl] * U[:, hj] + Y[:, hj] * U[:, hl])
        F = kappa_dt * self.features(Y)
        F[:, self.ih] += Fh
        F[:, self.ig] += U
        return -F

    def _fixed_rows(self) -> tuple[list, list, list]:
        """Dense rows (A, b) and cones after the scenario block."""
        m = self.m
        A_rows: list[np.ndarray] = []
        b_rows: list[float] = []
        cones = []
        # σ ≥ ε
        a = np.zeros(m)
        a[self.isig] = -1.0
        A_rows.append(a)
        b_rows.append(-self.cfg.epsilon)
        if self._diag:
            # Σ t_j ≤ σ − d
            a = np.zeros(m)
            a[self.it] = 1.0
            a[self.isig] = -1.0
            a[self.id] = 1.0
            A_rows.append(a)
            b_rows.append(0.0)
        cones.append(clarabel.NonnegativeConeT(len(A_rows)))
        # ‖H‖_F ≤ 1: s = (1, w ⊙ h)
        a = np.zeros(m)
        A_rows.append(a)
        b_rows.append(1.0)
        w = np.where(self._hj == self._hl, 1.0, math.sqrt(2.0))
        for k in range(len(self.hpairs)):
            a = np.zeros(m)
            a[self.ih[k]] = -w[k]
            A_rows.append(a)
            b_rows.append(0.0)
        cones.append(clarabel.SecondOrderConeT(1 + len(self.hpairs)))
        if self.cfg.structure == "full":
            cones.append(self._psd_rows(A_rows, b_rows))
        else:
            cones.extend(self._diagonal_rows(A_rows, b_rows))
        return A_rows, b_rows, cones

    def _psd_rows(self, A_rows: list, b_rows: list) -> clarabel.PSDTriangleConeT:
        """Append the rows of M ⪰ 0 (``structure: full``); return its cone.

        M = [[−H − σI, −g/2], [−gᵀ/2, σ − d]]; the slack is s = svec(M) = −A z,
        the upper triangle by columns with the off-diagonals × √2 (Clarabel's
        PSD triangle convention).
        """
        n, m = self.n, self.m
        hidx = {pair: k for k, pair in enumerate(self.hpairs)}
        r2 = math.sqrt(2.0)
        for c in range(n + 1):
            for r in range(c + 1):
                a = np.zeros(m)  # a = −(coefficients of M_rc)
                if c < n:
                    a[self.ih[hidx[(r, c)]]] = 1.0 if r == c else r2
                    if r == c:
                        a[self.isig] = 1.0
                elif r < n:
                    a[self.ig[r]] = 0.5 * r2
                else:
                    a[self.isig] = -1.0
                    a[self.id] = 1.0
                A_rows.append(a)
                b_rows.append(0.0)
        return clarabel.PSDTriangleConeT(n + 1)

    def _diagonal_rows(self, A_rows: list, b_rows: list) -> list[clarabel.SecondOrderConeT]:
        """Append the rows of 4 D_j t_j ≥ g_j² per joint (diagonal H); return their cones.

        D_j = −h_j − σ; each is the rotated cone written as the second-order
        cone s = (D_j + t_j, g_j, D_j − t_j) of size 3.
        """
        cones = []
        for j in range(self.n):
            for sign_t, use_g in ((1.0, False), (0.0, True), (-1.0, False)):
                a = np.zeros(self.m)
                if use_g:
                    a[self.ig[j]] = -1.0
                else:
                    a[self.ih[j]] = 1.0
                    a[self.isig] = 1.0
                    a[self.it[j]] = -sign_t
                A_rows.append(a)
                b_rows.append(0.0)
            cones.append(clarabel.SecondOrderConeT(3))
        return cones

    def _settings(self) -> clarabel.DefaultSettings:
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.input_sparse_dropzeros = False
        s.chordal_decomposition_enable = False
        s.max_iter = self.cfg.max_iter
        tol = self.cfg.tolerance
        s.tol_gap_abs = tol
        s.tol_gap_rel = tol
        s.tol_feas = tol
        s.tol_ktratio = max(1e-6, min(1e-2, tol))
        s.max_threads = 1
        return s

    def _slots_for(self, rows: int) -> "_Slots":
        """The solver for ``rows`` scenario rows: the smallest prepared one
        with room (a multiple of ``slot_step``). A free slot holds the trivial
        row ``0 ≤ 1`` but still costs the interior-point method work (128
        slots for 40 rows took 2.4× the time of 40), so there is one solver
        per size, each set up once (at start-up up to ``slots``, later sizes
        the first time a tick needs them) and reused from then on."""
        step = self.cfg.slot_step
        size = max(step, -(-rows // step) * step)
        pool = self._pool.get(size)
        if pool is None:
            pool = self._pool[size] = self._setup(size)
        return pool

    def _setup(self, slots: int) -> "_Slots":
        """A solver for ``slots`` scenario rows, with fixed sparsity."""
        fixed_A, fixed_b, cones = self._fixed_rows()
        m = self.m
        scen = np.zeros((slots, m))
        scen[:, self.ih] = 1.0
        scen[:, self.ig] = 1.0
        scen[:, self.id] = 1.0
        A = np.vstack([scen, np.array(fixed_A)])
        A_buf = np.zeros_like(A)
        A_buf[slots:] = A[slots:]
        b_buf = np.concatenate([np.ones(slots), fixed_b])
        # Built with the real (zero) values but the full structure.
        Acsc, mask_T = fixed_pattern_csc(A, A_buf)
        P = sparse.csc_matrix((m, m))
        qv = np.zeros(m)
        qv[self.id] = -1.0
        solver = clarabel.DefaultSolver(P, qv, Acsc, b_buf.copy(),
                                        [clarabel.NonnegativeConeT(slots)] + cones, self._settings())
        cols, rows = np.nonzero(mask_T)  # (mask_T[c, r]: entry A[r, c], in CSC order)
        return _Slots(slots, solver, A_buf, b_buf, rows * m + cols)

    # ---------------------------------------------------------------- build
    def build(self, samples: Samples, frame: BallFrame, target: np.ndarray | None = None,
              basis: np.ndarray | None = None, initial: tuple | None = None) -> ConstructionResult:
        """Solve (17) for ``samples`` (:class:`Samples`: the points, their
        clearances, the state's, optional (16c) inputs ``U``, lazily known
        values) in the ball ``frame`` (:class:`BallFrame`, kept by the
        barrier). ``target`` (unit-ball coordinates): maximise
        ``b(target)`` instead of ``d = b(0)``. The filter uses it when the
        state is already inside the margin: there ``d`` is pinned by the
        centre row at a negative value, every ``(H, g)`` is then optimal and
        the solver may return an empty ``B``; maximising ``b`` at a point
        towards larger clearance puts ``B`` where the state can go.
        ``basis`` (n, n orthonormal): the ``aligned`` structure's ``V``
        (default :func:`.basis.aligned_basis` of the samples). ``initial``: rows to
        load first instead of the lowest ones (a rebuild after adding a
        sample passes the previous active set plus the new row).
        A lazily known row (``samples.exact`` False) is refined before it is loaded
        into the solver and whenever its bound is violated; a row satisfied
        at a lower bound is satisfied at its value, so the result is that of
        the fully known samples (the same rows are loaded first and the same
        rows found violated). Never raises on numerical trouble: a failure
        comes back as ``status``."""
        t0 = time.perf_counter()
        cfg = self.cfg
        h_hat = samples.h_hat
        try:
            if not np.all(np.isfinite(h_hat)) or not math.isfinite(samples.h_center_hat):
                return self._fail("non-finite samples", t0)
            V, Y, F, rhs = self._program(samples, target, basis)
            if not np.all(np.isfinite(F)) or not np.all(np.isfinite(rhs)):
                return self._fail("non-finite samples", t0)
            R = len(rhs)
            # Rows most likely to bind: the lowest clearance measured against
            # the unconstrained optimum b = (1 − ‖y‖²)/√n (the S-procedure cap).
            ideal = (1.0 - np.einsum("ij,ij->i", Y, Y)) / math.sqrt(self.n)
            lazy = LazyRows(rhs, len(h_hat), samples.refine, samples.exact)
            if initial is not None:
                active = sorted({0, *(int(i) for i in initial if 0 <= int(i) < R)})
            else:
                active = [0] + list(lazy.lowest(ideal, max(0, cfg.initial_rows - 1)) + 1)
            lazy.ensure(np.asarray(active[1:], dtype=int) - 1)
            # A row is violated beyond what the solver itself guarantees: with
            # tolerance 1e-1 its optimum misses rows by ~1e-3 by design, and a
            # 1e-7 test then never converged (every 1e-1 build failed).
            vtol = max(cfg.violation_tol, cfg.tolerance)
            out = self._active_set(F, rhs, active, lazy, vtol)
            if out.z is None:
                return self._fail(out.status, t0, out.iterations, out.rounds)
            if out.worst > 10 * vtol + 1e-6:
                return self._fail(f"active set did not converge (violation {out.worst:.2e})", t0,
                                  out.iterations, out.rounds)
            return self._solved(out, V, frame, t0)
        except (ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
            return self._fail(f"error: {' '.join(str(exc).split())}", t0)

    def _program(self, samples: Samples, target: np.ndarray | None, basis: np.ndarray | None
                 ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:
        """The rows of (17) ``F z ≥ rhs`` (the centre row first, then one per
        sample, then the optional (16c) rows) and the objective (set on
        ``self``), as ``(V, Y, F, rhs)``: ``V`` the aligned basis (or None)
        and ``Y`` the samples in it."""
        cfg = self.cfg
        Y, h_hat, U = samples.Y, samples.h_hat, samples.U
        V = None
        if cfg.structure == "aligned":
            V = aligned_basis(Y, h_hat) if basis is None else basis
            Y = Y @ V
            if U is not None:
                U = U @ V
        objective = np.zeros(self.m)
        objective[self.id] = -1.0
        if target is not None:
            tgt = np.asarray(target, dtype=float)[None, :]
            objective = -self.features(tgt @ V if V is not None else tgt)[0]
        self._objective = objective
        F = np.zeros((len(Y) + 1, self.m))  # the centre row (d ≥ … : φ(0) = e_d), then the samples
        F[0, self.id] = 1.0
        self.features(Y, F[1:])
        rhs = np.concatenate([[samples.h_center_hat], h_hat])
        if cfg.cbf_rows and U is not None:
            F = np.vstack([F, self.cbf_features(Y, U, cfg.kappa_dt)])
            rhs = np.concatenate([rhs, np.zeros(len(Y))])
        return V, Y, F, rhs

    def _active_set(self, F: np.ndarray, rhs: np.ndarray, active: list, lazy: LazyRows,
                    vtol: float) -> _ActiveSet:
        """Solve on the ``active`` rows, add the violated ones, repeat (at most
        ``max_rounds`` additions)."""
        cfg, R = self.cfg, len(rhs)
        total_iter = 0
        for rnd in range(1, cfg.max_rounds + 2):
            z, zdual, status, iters = self.solve_active(F[active], rhs[active])
            total_iter += iters
            if z is None:
                return _ActiveSet(None, None, status, active, math.nan, rnd, total_iter)
            viol = F @ z - rhs
            lazy.settle(viol, F, z, vtol)
            worst = float(viol.max())
            bad = np.flatnonzero(viol > vtol)
            in_set = np.zeros(R, dtype=bool)
            in_set[active] = True
            bad = bad[~in_set[bad]]
            if bad.size == 0 or rnd > cfg.max_rounds:
                break
            bad = bad[np.argsort(-viol[bad])]
            # Never drop rows: with a non-unique optimum (e.g. d pinned by
            # the centre row, every other dual zero) dropping zero-dual
            # rows lets the solution wander and the loop cycles. The set
            # only grows (a larger solver is taken from the pool).
            if rnd == 1 and self.prune_first_round:
                thresh = cfg.support_dual_tol * max(1.0, float(np.sum(zdual)))
                active = [a for a, du in zip(active, zdual) if a == 0 or du > thresh]
            active = active + list(bad)
        return _ActiveSet(z, zdual, status, active, worst, rnd, total_iter)

    #: After the first solve, keep only its binding rows (non-zero dual, and
    #: the centre row) before adding the violated ones; from the second round
    #: on the set only grows, as before (so it cannot cycle). Of the rows
    #: loaded first ~7 bind (of 24, measured with that initial count), and
    #: the later solves are on about half the rows (window: 28.5 -> 14.6 rows
    #: in the final solve). Same program, same
    #: optimum (every row is still checked); False: never drop rows.
    prune_first_round = True

    def _solved(self, out: _ActiveSet, V: np.ndarray | None, frame: BallFrame,
                t0: float) -> ConstructionResult:
        """The barrier of solution ``z`` (back in the original coordinates) and
        its support: the sample rows whose dual exceeds ``support_dual_tol``."""
        z, zdual, active = out.z, out.zdual, out.active
        assert z is not None and zdual is not None  # (a solved outcome)
        thresh = self.cfg.support_dual_tol * max(1.0, float(np.sum(zdual)))
        binding = tuple(a for a, du in zip(active, zdual) if du > thresh)
        support = sum(1 for a in binding if a != 0)
        H = np.zeros((self.n, self.n))
        H[self._hj, self._hl] = z[self.ih]
        H[self._hl, self._hj] = z[self.ih]
        g = z[self.ig].copy()
        if V is not None:
            H = V @ H @ V.T
            g = V @ g
        barrier = QuadraticBarrier(H, g, float(z[self.id]), np.array(frame.center, float),
                                   float(frame.radius), float(frame.scale))
        return ConstructionResult(barrier, "solved", (time.perf_counter() - t0) * 1e3,
                                  out.iterations, out.rounds, support, len(active),
                                  max(0.0, out.worst), float(z[self.isig]), tuple(active), binding)

    def solve_active(self, Fa: np.ndarray, ra: np.ndarray):
        """One Clarabel solve of the program over the active rows (the
        benchmarks count calls to it: solves per build).

        Args:
            Fa: the active rows' coefficients (k, m).
            ra: their right-hand sides (k,).

        Returns:
            ``(z, zdual, status, iterations)``; ``z`` and ``zdual`` (the
            active rows' duals) are None when the solve failed or is not finite.
        """
        k = Fa.shape[0]
        pool = self._slots_for(k)
        A, b = pool.A, pool.b
        A[: pool.slots] = 0.0
        A[:k] = Fa
        b[: pool.slots] = 1.0
        b[:k] = ra
        # Lists, not arrays: Clarabel copies a numpy array element by element
        # (426 entries of A: 55-78 µs a call, as a list 25 µs; the same doubles).
        pool.solver.update(q=self._objective.tolist(), A=A.ravel().take(pool.data_idx).tolist(),
                           b=b.tolist())
        sol = pool.solver.solve()
        status = str(sol.status)
        iters = int(sol.iterations)
        if not status.endswith("Solved"):  # Solved, AlmostSolved
            return None, None, status, iters
        z = np.array(sol.x)
        zdual = np.array(sol.z)[:k]
        if not np.all(np.isfinite(z)):
            return None, None, "non-finite solution", iters
        return z, zdual, status, iters

    def _fail(self, status: str, t0: float, iters: int = 0, rounds: int = 0) -> ConstructionResult:
        return ConstructionResult(None, status, (time.perf_counter() - t0) * 1e3, iters, rounds, 0, 0)

