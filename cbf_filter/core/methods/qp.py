"""SCB-QP: the command closest to the nominal that keeps the state in ``B``.

    min_u ½‖u − u_nom‖²   s.t.   lo ≤ u ≤ hi,   barrier row(s)

``lo``/``hi`` merge the velocity box (scaled) with the joint-position-limit
barriers ``u_j ≤ κ_q (upper_j − q_j)``, ``u_j ≥ −κ_q (q_j − lower_j)``
(discrete-time, ``κ_q ≤ 1/dt``: the joint cannot pass its limit in one tick).

Barrier forms for the quadratic barrier ``b(v) = d + gᵀv − vᵀPv``
(``P = −H ≻ 0``, ``v = u·dt/r`` the step in normalised units, ``γ = κ·dt``):

* ``ExactBarrierQP`` (Clarabel, one second-order cone): the discrete-time
  condition ``b(v) ≥ (1 − γ) b(0)`` exactly. With ``P = LLᵀ`` it is
  ``‖Lᵀv − ½L⁻¹g‖² ≤ γd + ¼‖L⁻¹g‖²`` — the state is inside ``B`` at the next
  tick when ``γ = 1``. The linearised row ``gᵀv ≥ −γd`` over-estimates a
  concave ``b`` along the step (docs/method.md, "Trap 2").
* ``LinearQP`` (OSQP, linear rows only): ``a_k·u ≥ c_k``. Used by the
  linearised-SDF method and by the conservative linear form of the barrier,
  ``gᵀv − λ_max(P)·ρ² ≥ −γd`` with ``ρ ≥ ‖v‖`` over the box.

Both are set up once with fixed sparsity and updated in place each tick.
Every OSQP solve starts cold (x = y = 0, the initial ``rho``): a warm start
and OSQP's adapted ``rho`` would carry earlier ticks into this one, so a
tick could not be re-run on its own from a bag (``cbf-filter refilter``
compares bit for bit). The QPs are small enough that a cold start is not
measurably slower (docs/benchmarks.md, "Single measurements").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import clarabel
import numpy as np
import osqp
from scipy import sparse


def fixed_pattern_csc(pattern: np.ndarray, values: np.ndarray) -> tuple[sparse.csc_matrix, np.ndarray]:
    """A CSC matrix with the structural nonzeros of ``pattern`` holding
    ``values`` (explicit zeros kept), and the transposed mask that reads a
    dense matrix's entries in CSC order: ``dense.T[mask_T]`` is the data
    array a solver's in-place update expects, with the sparsity fixed once."""
    mask_T = (pattern != 0).T
    rows, cols = np.nonzero(pattern)
    pat = sparse.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=pattern.shape)
    pat.sort_indices()
    return (sparse.csc_matrix((values.T[mask_T], pat.indices.copy(), pat.indptr.copy()),
                              shape=pattern.shape), mask_T)


RHO = 0.1  # OSQP's initial step size (its default)


def solve_cold(prob: "osqp.OSQP"):
    """``prob.solve()`` from OSQP's cold start, independent of earlier solves."""
    prob.update_settings(rho=RHO)
    prob.warm_start(x=np.zeros(prob.n), y=np.zeros(prob.m))
    return prob.solve(raise_error=False)  # a failure is a status here


@dataclass
class QPResult:
    u: np.ndarray | None
    status: str
    solve_ms: float

    @property
    def ok(self) -> bool:
        return self.u is not None


def joint_bounds(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray,
                 kappa_q: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint ``lo ≤ u ≤ hi`` from the velocity box and the position-limit
    barriers. A joint beyond a limit gets a bound that drives it back (never
    an empty interval: the box always wins)."""
    hi = np.minimum(vmax, kappa_q * (upper - q))
    lo = np.maximum(-vmax, -kappa_q * (q - lower))
    hi = np.clip(hi, -vmax, vmax)
    lo = np.clip(lo, -vmax, vmax)
    bad = lo > hi
    if np.any(bad):
        mid = np.clip(0.5 * (lo + hi), -vmax, vmax)
        lo = np.where(bad, mid, lo)
        hi = np.where(bad, mid, hi)
    return lo, hi


def ellipsoid_projection(u0: np.ndarray, P: np.ndarray, g: np.ndarray, c: float, alpha: float,
                         rtol: float = 1e-13, max_iter: int = 40) -> np.ndarray | None:
    """The point of ``E = {u : α² uᵀPu − α gᵀu ≤ c}`` (``P ≻ 0``) closest to ``u0``.

    With ``P = QΛQᵀ`` and ``x = Qᵀu`` the centre is ``x_c = Qᵀg/(2αΛ)`` and
    ``E`` is ``Σ α²Λ_i (x_i − x_c,i)² ≤ ρ``, ``ρ = c + α² Σ Λ_i x_c,i²``. The
    KKT point for a multiplier ``λ ≥ 0`` is ``x(λ) = x_c + (a − x_c)/(1 + 2λα²Λ)``
    (``a = Qᵀu0``), and ``s(λ) = Σ α²Λ_i (a_i − x_c,i)²/(1 + 2λα²Λ_i)²``
    decreases to 0; the projection is ``x(λ*)`` with ``s(λ*) = ρ`` (``λ = 0``
    when ``u0 ∈ E``). ``λ*`` is the root of ``1/√s(λ) − 1/√ρ``, increasing and
    concave in ``λ`` (the trust-region secular equation): Newton from ``λ = 0``
    approaches it from below monotonically, in a few steps. Returns None when
    ``E`` is (nearly) a point or empty, or Newton does not settle to ``rtol``
    in ``s`` within ``max_iter`` steps (the caller then uses the cone solver)."""
    lam_, Q = np.linalg.eigh(P)
    if not lam_[0] > 0.0:
        return None
    k = 2.0 * alpha * alpha * lam_
    xc = (Q.T @ g) / (2.0 * alpha * lam_)
    rho = c + 0.5 * float(k @ (xc * xc))
    e = Q.T @ u0 - xc
    w = 0.5 * k * e * e  # s(λ) = Σ w_i / (1 + k_i λ)²
    s = float(w.sum())
    if not rho > 1e-300:
        return None
    if s <= rho:
        return u0.copy()
    # (Python floats: seven terms a step, where numpy's per-call cost is most of it.)
    kw = list(zip(k.tolist(), w.tolist()))
    lam, inv_sqrt_rho = 0.0, rho ** -0.5
    for _ in range(max_iter):
        s = half_ds = 0.0  # s(λ) and −½ s'(λ) = Σ w_i k_i/(1 + k_i λ)³
        for ki, wi in kw:
            inv = 1.0 / (1.0 + ki * lam)
            r = wi * inv * inv
            s += r
            half_ds += r * ki * inv
        if abs(s - rho) <= rtol * rho:
            return Q @ (xc + e / (1.0 + k * lam))
        # Newton on F(λ) = s^(-1/2) − ρ^(-1/2), F'(λ) = s^(-3/2) · (−½ s'(λ))
        lam -= (s ** -0.5 - inv_sqrt_rho) * s * math.sqrt(s) / half_ds
    return None


class ExactBarrierQP:
    """Clarabel SOCP with ``n`` variables: box rows and one cone of size n+1."""

    #: Return clip(u_nom) without a solve when it meets the barrier row
    #: (False: always solve; tests compare the two).
    shortcut = True

    #: Try the projection of ``u_nom`` onto the barrier's ellipsoid alone
    #: (:func:`ellipsoid_projection`, no box) first: when it lies in the box
    #: it is the optimum, for the same reason as the shortcut, and costs
    #: ~40 µs against ~0.4 ms a Clarabel solve (Panda block: most of the
    #: constructed ticks' QPs). False: Clarabel whenever the shortcut misses.
    projection = True

    def __init__(self, n: int, tolerance: float = 1e-8) -> None:
        self.n = n
        P = sparse.identity(n, format="csc")
        # rows: u ≤ hi (n), −u ≤ −lo (n), SOC: s = (√ρ, Lᵀ α u − c) = b − A u
        A = np.vstack([np.eye(n), -np.eye(n), np.zeros((1, n)), np.ones((n, n))])
        self._A = np.vstack([np.eye(n), -np.eye(n), np.zeros((1, n)), np.zeros((n, n))])
        Acsc, self._mask_T = fixed_pattern_csc(A, self._A)
        self._b = np.zeros(3 * n + 1)
        self._b[: 2 * n] = 1.0
        self._b[2 * n] = 1.0
        cones = [clarabel.NonnegativeConeT(2 * n), clarabel.SecondOrderConeT(n + 1)]
        s = clarabel.DefaultSettings()
        s.verbose = False
        s.presolve_enable = False
        s.input_sparse_dropzeros = False
        s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = tolerance
        s.max_iter = 60
        s.max_threads = 1
        self._solver = clarabel.DefaultSolver(P, np.zeros(n), Acsc, self._b.copy(), cones, s)

    @staticmethod
    def meets_row(u: np.ndarray, H: np.ndarray, g: np.ndarray, d: float, alpha: float,
                  gamma: float) -> bool:
        """Whether ``u`` meets the barrier row ``vᵀHv + gᵀv + γd ≥ 0``, ``v = α·u``
        (the exact form of ``b(q + uT) ≥ (1 − γ) b(q)``)."""
        v = alpha * u
        return bool(v @ H @ v + g @ v + gamma * d >= 0.0)

    def solve(self, u_nom: np.ndarray, lo: np.ndarray, hi: np.ndarray, H: np.ndarray, g: np.ndarray,
              d: float, alpha: float, gamma: float) -> QPResult:
        """``alpha = dt/r`` maps a velocity to a normalised step; ``gamma = κ dt``."""
        t0 = time.perf_counter()
        n = self.n
        try:
            L = np.linalg.cholesky(-H)
        except np.linalg.LinAlgError:
            return QPResult(None, "barrier Hessian not negative definite", 0.0)
        w = np.linalg.solve(L, g)  # L⁻¹ g
        rho = gamma * d + 0.25 * float(w @ w)
        if not rho >= 0.0:
            return QPResult(None, "barrier set unreachable (empty or behind the state)",
                            (time.perf_counter() - t0) * 1e3)
        # The box's own minimiser clip(u_nom) is the optimum whenever it meets
        # the barrier row (a minimiser over a superset that lies in the set):
        # vᵀHv + gᵀv + γd ≥ 0 at v = α·clip(u_nom). Most constructed ticks
        # (window scene: 9 in 10) need no solve.
        u_box = np.clip(np.asarray(u_nom, float), lo, hi)
        if self.shortcut and self.meets_row(u_box, H, g, d, alpha, gamma):
            return QPResult(u_box, "solved (nominal in the barrier set)",
                            (time.perf_counter() - t0) * 1e3)
        if self.projection:
            u_p = ellipsoid_projection(np.asarray(u_nom, float), -H, g, gamma * d, alpha)
            if u_p is not None and np.all(u_p >= lo) and np.all(u_p <= hi):
                return QPResult(u_p, "solved (projection inside the box)",
                                (time.perf_counter() - t0) * 1e3)
        A, b = self._A, self._b
        A[2 * n + 1:] = -alpha * L.T
        b[:n] = hi
        b[n: 2 * n] = -lo
        b[2 * n] = math.sqrt(rho)
        b[2 * n + 1:] = -0.5 * w
        self._solver.update(q=-np.asarray(u_nom, float), A=A.T[self._mask_T], b=b)
        sol = self._solver.solve()
        status = str(sol.status)
        ms = (time.perf_counter() - t0) * 1e3
        if not status.endswith("Solved"):
            return QPResult(None, f"SOCP {status}", ms)
        u = np.array(sol.x)
        if not np.all(np.isfinite(u)):
            return QPResult(None, "SOCP non-finite solution", ms)
        return QPResult(np.clip(u, lo, hi), "solved", ms)


def osqp_problem(P: sparse.csc_matrix, q: np.ndarray, A: sparse.csc_matrix, lower: np.ndarray,
                 upper: np.ndarray, tolerance: float, max_iter: int) -> osqp.OSQP:
    """An OSQP problem set up once with this module's settings (``RHO``, no
    polishing, warm starts); each tick only updates its vectors and ``Ax``."""
    prob = osqp.OSQP()
    prob.setup(P, q, A, lower.copy(), upper.copy(), verbose=False, rho=RHO, eps_abs=tolerance,
               eps_rel=tolerance, polishing=False, warm_starting=True, max_iter=max_iter)
    return prob


def most_demanding(G: np.ndarray, c: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """``(G, c)`` with at most ``rows`` rows of ``G·u ≥ c``: the ones with the
    largest ``c`` (the most demanding) when there are more."""
    if G.shape[0] <= rows:
        return G, c
    order = np.argsort(c)[::-1][:rows]
    return G[order], c[order]


class LinearQP:
    """OSQP with the box and up to ``rows`` linear rows ``a_k·u ≥ c_k``."""

    def __init__(self, n: int, rows: int, tolerance: float = 1e-7) -> None:
        self.n, self.rows = n, rows
        P = sparse.identity(n, format="csc")
        A = np.vstack([np.eye(n), np.ones((rows, n))])
        self._A = np.vstack([np.eye(n), np.zeros((rows, n))])
        Acsc, self._mask_T = fixed_pattern_csc(A, self._A)
        self._l = np.full(n + rows, -np.inf)
        self._u = np.full(n + rows, np.inf)
        self._l[:n], self._u[:n] = -1.0, 1.0
        self._prob = osqp_problem(P, np.zeros(n), Acsc, self._l, self._u, tolerance, 4000)

    def solve(self, u_nom: np.ndarray, lo: np.ndarray, hi: np.ndarray, G: np.ndarray,
              c: np.ndarray) -> QPResult:
        t0, n = time.perf_counter(), self.n
        G, c = most_demanding(G, c, self.rows)
        k, A = G.shape[0], self._A
        A[n:] = 0.0
        A[n: n + k] = G
        self._l[:n], self._u[:n] = lo, hi
        self._l[n:] = -np.inf
        self._l[n: n + k] = c
        self._prob.update(q=-np.asarray(u_nom, float), l=self._l, u=self._u, Ax=A.T[self._mask_T])
        res = solve_cold(self._prob)
        ms = (time.perf_counter() - t0) * 1e3
        status = str(res.info.status)
        if status not in ("solved", "solved inaccurate", "solved_inaccurate") or res.x is None:
            return QPResult(None, f"OSQP {status}", ms)
        u = np.asarray(res.x, dtype=float)
        if not np.all(np.isfinite(u)):
            return QPResult(None, "OSQP non-finite solution", ms)
        u = np.clip(u, lo, hi)
        if k and np.min(G[:k] @ u - c[:k]) < -1e-5 * (1.0 + np.abs(c[:k]).max()):
            return QPResult(None, "OSQP solution violates a barrier row", ms)
        return QPResult(u, "solved", ms)


class SoftLinearQP:
    """The recovery's last resort: the rows that demand motion made soft.

        min_{u, s}  ½ w ‖u − u_nom‖² + ½ ‖s‖²   s.t.  lo ≤ u ≤ hi,  a_k·u + s_k ≥ c_k,
                    s_k ≥ 0,  s_k = 0 where c_k ≤ 0

    A row with ``c_k > 0`` asks a pair inside the margin to open up; no
    command may meet all of them (two close pairs pulling a link in opposite
    directions, a gain the box cannot deliver), so they are met in least
    squares. A row with ``c_k ≤ 0`` only bounds how fast a pair outside the
    margin may close, which ``u = 0`` always meets: it stays hard, so the
    step away from one obstacle cannot be bought by driving a self-collision
    pair or a static obstacle's pair through its margin. Feasible whenever
    the box holds 0, and strongly convex; ``w`` (small) only breaks ties
    towards the nominal. OSQP, set up once."""

    def __init__(self, n: int, rows: int, weight: float = 1e-3, tolerance: float = 1e-6) -> None:
        self.n, self.rows = n, rows
        m = n + rows
        P = sparse.diags(np.concatenate([np.full(n, weight), np.ones(rows)]), format="csc")
        self.weight = weight
        # Constraint rows: [I 0] u-box, [G I] soft rows, [0 I] s ≥ 0.
        A = np.zeros((n + 2 * rows, m))
        A[:n, :n] = np.eye(n)
        A[n: n + rows, :n] = 1.0
        A[n: n + rows, n:] = np.eye(rows)
        A[n + rows:, n:] = np.eye(rows)
        self._A = A.copy()
        self._A[n: n + rows, :n] = 0.0
        Acsc, self._mask_T = fixed_pattern_csc(A, self._A)
        self._l = np.zeros(n + 2 * rows)
        self._u = np.full(n + 2 * rows, np.inf)
        self._l[:n], self._u[:n] = -1.0, 1.0
        self._q = np.zeros(m)
        self._prob = osqp_problem(P, self._q.copy(), Acsc, self._l, self._u, tolerance, 10000)

    def solve(self, u_nom: np.ndarray, lo: np.ndarray, hi: np.ndarray, G: np.ndarray,
              c: np.ndarray) -> QPResult:
        t0, n = time.perf_counter(), self.n
        G, c = most_demanding(G, c, self.rows)
        k, A = G.shape[0], self._A
        A[n: n + self.rows, :n] = 0.0
        A[n: n + k, :n] = G
        self._l[:n], self._u[:n] = lo, hi
        self._l[n: n + self.rows] = 0.0  # unused slots: 0·u + s ≥ 0
        self._l[n: n + k] = c
        slack_hi = self._u[n + self.rows:]
        slack_hi[:] = np.inf
        slack_hi[:k][c <= 0.0] = 0.0  # rows that 0 meets are hard
        self._q[:n] = -self.weight * np.asarray(u_nom, float)
        self._prob.update(q=self._q, l=self._l, u=self._u, Ax=A.T[self._mask_T])
        res = solve_cold(self._prob)
        ms = (time.perf_counter() - t0) * 1e3
        status = str(res.info.status)
        if status not in ("solved", "solved inaccurate", "solved_inaccurate") or res.x is None:
            return QPResult(None, f"OSQP {status}", ms)
        u = np.clip(np.asarray(res.x[:n], dtype=float), lo, hi)
        if not np.all(np.isfinite(u)):
            return QPResult(None, "OSQP non-finite solution", ms)
        return QPResult(u, "solved", ms)
