"""Violation-probability bounds of the scenario program (paper Sec. III-D).

Pure Python + numpy; no ROS.

Theorem 2 of the paper (taken from Garatti & Campi, "Risk and complexity in
scenario optimization", Th. 1 -- the paper's reference [31]) says: for ``N``
i.i.d. scenarios, a solution with ``k`` support constraints (the complexity
``c*``) and a confidence parameter ``beta`` in (0, 1),

    P^N { eps_lower(k) <= V(z*) <= eps_upper(k) } >= 1 - beta,       (18)

where, for ``k < N``, ``eps_lower = max(0, 1 - xi_upper)`` and
``eps_upper = 1 - xi_lower`` and ``xi_lower <= xi_upper`` are the two roots in
``[0, inf)`` of the polynomial equation (19)

    f(xi) = C(N,k) xi^(N-k)
            - beta/(2N) * sum_{i=k}^{N-1}  C(i,k) xi^(i-k)
            - beta/(6N) * sum_{i=N+1}^{4N} C(i,k) xi^(i-k)  = 0.      (19)

Numerics.  The binomials overflow a double long before the Table II sample
counts (C(6052, 50) ~ 1e125 is fine, but C(4N, k) for larger k is not), so
``f`` is never formed.  Write ``f = A - B`` with ``A = C(N,k) xi^(N-k) > 0``
and ``B > 0`` the two (positively weighted) sums.  With ``t = ln xi``

    g(t) = ln A - ln B = ln C(N,k) + (N-k) t - logsumexp_i(c_i + (i-k) t),

``c_i`` the log weights ``ln(beta/(2N)) + ln C(i,k)`` resp.
``ln(beta/(6N)) + ln C(i,k)`` (log-binomials from ``math.lgamma``).
``sign f(xi) = sign g(ln xi)``.  Because a log-sum-exp of affine functions is
convex, ``g`` is *concave* in ``t``: it has a single maximiser ``t*`` and at
most two zeros, one on either side.  ``g'(t) = (N-k) - E_w[i-k]`` (``w`` the
softmax weights) decreases from ``N-k > 0`` (``t -> -inf``) to
``(N-k) - (4N-k) < 0`` (``t -> +inf``), so ``t*`` is found by bisection on the
sign of ``g'``; each root is then bracketed by ``xi*`` and a point where
``f < 0`` (``xi = 0`` on the left, since ``f(0) = -beta/(2N) < 0``) and
bisected in ``xi`` to an absolute width of 1e-12.

Sample count (Lemma 3 / Algorithm 2).  The a-priori number of samples for a
target risk ``eps`` is the smallest ``N`` with ``eps_upper(N, k=e) <= eps``
where ``e`` is the number of decision variables (by Corollary 1,
``eps_upper(c*) <= eps_upper(e)`` whenever ``c* <= e``).  ``eps_upper(N, e)``
is decreasing in ``N``, so the search is an exponential bracket followed by a
bisection over integers -- the paper's two-level dichotomic search without its
heuristics.  With ``e = 50`` and ``beta = 0.05`` it reproduces Table II
(138, 177, 240, 368, 750, 1513 for risk 0.5 ... 0.05) except that the strict
rule gives 241 for risk 0.3 (``eps_upper(240) = 0.3006``); Algorithm 2
accepts within a tolerance ``eps_p``, and ``tolerance=1e-3`` gives 240.
"""

from __future__ import annotations

import functools
import math
from numbers import Integral
from typing import Tuple

import numpy as np

__all__ = [
    "PAPER_TABLE_II",
    "a_posteriori_bound",
    "decision_dimension",
    "f19_sign",
    "format_report",
    "log_poly19",
    "sample_count",
    "table_ii",
    "violation_bounds",
]

#: Table II of the paper: (risk, number of samples) for beta = 0.05, e = 50.
PAPER_TABLE_II: Tuple[Tuple[float, int], ...] = (
    (0.5, 138),
    (0.4, 177),
    (0.3, 240),
    (0.2, 368),
    (0.1, 750),
    (0.05, 1513),
)

_XTOL = 1e-12  # absolute bisection width on xi


# --------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------

def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return value


def _check_beta(beta: object) -> float:
    try:
        b = float(beta)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"beta must be a number in (0, 1), got {beta!r}") from None
    if not (0.0 < b < 1.0):  # also rejects NaN
        raise ValueError(f"beta must be in (0, 1), got {beta!r}")
    return b


def _check_nk(N: object, k: object) -> Tuple[int, int]:
    n = _check_int("N", N, 1)
    kk = _check_int("k", k, 0)
    if kk >= n:
        raise ValueError(f"k must satisfy 0 <= k < N, got k={kk} with N={n}")
    return n, kk


# --------------------------------------------------------------------------
# eq. (19) in log space
# --------------------------------------------------------------------------

def _log_comb(i: int, k: int) -> float:
    """ln C(i, k) for integers 0 <= k <= i, via lgamma."""
    return math.lgamma(i + 1) - math.lgamma(k + 1) - math.lgamma(i - k + 1)


@functools.lru_cache(maxsize=256)
def _coefficients(N: int, k: int, beta: float) -> Tuple[float, int, np.ndarray, np.ndarray]:
    """Log-weights of eq. (19) for fixed (N, k, beta).

    Returns ``(ln C(N,k), N-k, c, p)``: ``B(xi) = sum_j exp(c_j) xi^(p_j)``
    with ``p_j = i - k`` for ``i in {k..N-1} U {N+1..4N}``.
    """
    i = np.concatenate([np.arange(k, N), np.arange(N + 1, 4 * N + 1)])
    lg = np.array([math.lgamma(float(m) + 1.0) for m in range(4 * N + 1)])
    log_comb = lg[i] - lg[k] - lg[i - k]
    w = np.where(i < N, math.log(beta / (2.0 * N)), math.log(beta / (6.0 * N)))
    c = log_comb + w
    p = (i - k).astype(float)
    c.setflags(write=False)
    p.setflags(write=False)
    return _log_comb(N, k), N - k, c, p


def _g(t: float, coef: Tuple[float, int, np.ndarray, np.ndarray]) -> float:
    """g(t) = ln A - ln B at t = ln xi (concave in t)."""
    la, e, c, p = coef
    z = c + p * t
    m = float(z.max())
    return la + e * t - (m + math.log(float(np.exp(z - m).sum())))


def _dg(t: float, coef: Tuple[float, int, np.ndarray, np.ndarray]) -> float:
    """g'(t) = (N-k) - E_w[i-k], w = softmax(c + p t); decreasing in t."""
    _, e, c, p = coef
    z = c + p * t
    w = np.exp(z - z.max())
    return e - float((w * p).sum() / w.sum())


def log_poly19(xi: float, N: int, k: int, beta: float) -> float:
    """Signed log-magnitude comparison for eq. (19): ``ln A - ln B``.

    ``A = C(N,k) xi^(N-k)`` is the first term of (19) and ``B`` the sum of
    the two subtracted sums, so ``f(xi) = A - B`` and the returned value has
    the sign of ``f(xi)`` (``f = B (e^g - 1)``).  At ``xi = 0`` it returns
    ``-inf`` (``f(0) = -beta/(2N) < 0``).  Valid for ``0 <= k < N``.
    """
    N, k = _check_nk(N, k)
    beta = _check_beta(beta)
    xi = float(xi)
    if not xi >= 0.0:
        raise ValueError(f"xi must be >= 0, got {xi!r}")
    if xi == 0.0:
        return -math.inf
    return _g(math.log(xi), _coefficients(N, k, beta))


def f19_sign(xi: float, N: int, k: int, beta: float) -> int:
    """Sign (-1, 0, +1) of the left-hand side ``f(xi)`` of eq. (19)."""
    v = log_poly19(xi, N, k, beta)
    return (v > 0) - (v < 0)


# --------------------------------------------------------------------------
# roots and bounds
# --------------------------------------------------------------------------

def _maximiser(coef: Tuple[float, int, np.ndarray, np.ndarray]) -> float:
    """t* = argmax g(t), by bisection on the sign of the decreasing g'."""
    lo, hi = -1.0, 1.0
    while _dg(lo, coef) <= 0.0:
        lo *= 2.0
    while _dg(hi, coef) >= 0.0:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid == lo or mid == hi:
            break
        if _dg(mid, coef) > 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return 0.5 * (lo + hi)


def _bisect_xi(lo: float, hi: float, lo_positive: bool,
               coef: Tuple[float, int, np.ndarray, np.ndarray]) -> Tuple[float, float]:
    """Bisect the sign change of f in [lo, hi] to width _XTOL.

    ``lo_positive`` says which end has f > 0.  Returns the bracket
    ``(lo, hi)`` after bisection; f keeps its sign pattern at the ends.
    """
    while hi - lo > _XTOL:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        pos = mid > 0.0 and _g(math.log(mid), coef) > 0.0
        if pos == lo_positive:
            lo = mid
        else:
            hi = mid
    return lo, hi


@functools.lru_cache(maxsize=4096)
def _roots(N: int, k: int, beta: float) -> Tuple[float, float]:
    coef = _coefficients(N, k, beta)
    t_star = _maximiser(coef)
    if _g(t_star, coef) <= 0.0:
        # Cannot happen for 0 <= k < N, 0 < beta < 1 (Garatti & Campi show
        # two roots exist); kept as a loud guard against numerical trouble.
        raise ArithmeticError(
            f"eq. (19) has no positive region for N={N}, k={k}, beta={beta}")
    xi_star = math.exp(t_star)
    # Lower root: f(0) < 0 < f(xi*).
    lo, hi = _bisect_xi(0.0, xi_star, False, coef)
    xi_lower = 0.5 * (lo + hi)
    # Upper root: f(xi*) > 0 > f(xi_hi); find xi_hi by doubling in t.
    step = 1e-3
    t_hi = t_star + step
    while _g(t_hi, coef) > 0.0:
        step *= 2.0
        t_hi = t_star + step
    lo, hi = _bisect_xi(xi_star, math.exp(t_hi), True, coef)
    xi_upper = 0.5 * (lo + hi)
    return xi_lower, xi_upper


def xi_roots(N: int, k: int, beta: float) -> Tuple[float, float]:
    """The two roots ``xi_lower <= xi_upper`` of eq. (19) in ``[0, inf)``.

    Accurate to an absolute 1e-12 (bisection bracket half-width).
    """
    N, k = _check_nk(N, k)
    beta = _check_beta(beta)
    return _roots(N, k, beta)


def violation_bounds(N: int, k: int, beta: float) -> Tuple[float, float]:
    """``(eps_lower, eps_upper)`` of Theorem 2 for ``N`` samples, ``k`` support
    constraints and confidence ``beta``.

    ``eps_lower = max(0, 1 - xi_upper)``, ``eps_upper = 1 - xi_lower``, with
    ``xi_lower <= xi_upper`` the roots of eq. (19).  With probability
    ``>= 1 - beta`` over the draw of the samples,
    ``eps_lower <= V(z*) <= eps_upper``.

    Raises ``ValueError`` unless ``N > k >= 0`` are integers and
    ``0 < beta < 1``.
    """
    xi_lower, xi_upper = xi_roots(N, k, beta)
    return max(0.0, 1.0 - xi_upper), 1.0 - xi_lower


@functools.lru_cache(maxsize=4096)
def _a_posteriori(N: int, k: int, beta: float) -> float:
    if k == N:
        return 1.0
    return 1.0 - _roots(N, k, beta)[0]


def a_posteriori_bound(N: int, support_count: int, beta: float) -> float:
    """A-posteriori violation bound ``eps_upper(N, k=c*)`` of Theorem 2.

    ``support_count`` is the measured complexity ``c*`` of the solved
    program.  For ``c* = N`` the bound is the trivial 1 (Garatti & Campi's
    convention; eq. (19) has no root then).  Memoised with
    ``functools.lru_cache`` on ``(N, c*, beta)`` because the filter calls it
    every tick with the same ``N`` and small integer ``c*``: a cached call
    costs a dictionary look-up plus argument checks.

    Raises ``ValueError`` unless ``N >= 1``, ``0 <= support_count <= N`` and
    ``0 < beta < 1``.
    """
    n = _check_int("N", N, 1)
    k = _check_int("support_count", support_count, 0)
    if k > n:
        raise ValueError(
            f"support_count must be <= N, got support_count={k} with N={n}")
    return _a_posteriori(n, k, _check_beta(beta))


# --------------------------------------------------------------------------
# sample count (Lemma 3 / Algorithm 2)
# --------------------------------------------------------------------------

def sample_count(risk: float, beta: float = 0.05, dim: int = 50,
                 n_max: int = 100000, tolerance: float = 0.0) -> int:
    """Smallest ``N > dim`` with ``eps_upper(N, k=dim, beta) <= risk + tolerance``.

    Lemma 3 with Corollary 1: ``N`` such samples give
    ``P^N{V(z*) <= eps_upper(dim)} >= 1 - beta``, and, since the complexity
    never exceeds the number of decision variables ``dim``, the same holds for
    the a-posteriori bound.  ``eps_upper(N, dim)`` decreases in ``N``, so the
    search brackets exponentially from ``N = dim + 1`` and then bisects.

    ``tolerance`` plays the role of Algorithm 2's ``eps_p`` (accept a bound
    within ``tolerance`` of the target); ``tolerance=1e-3`` reproduces the
    paper's 240 for risk 0.3 where the strict rule gives 241.

    Raises ``ValueError`` for ``risk`` outside (0, 1), ``beta`` outside
    (0, 1), ``dim < 0``, ``tolerance < 0`` or when ``n_max`` samples do not
    suffice.
    """
    try:
        r = float(risk)
    except (TypeError, ValueError):
        raise ValueError(f"risk must be a number in (0, 1), got {risk!r}") from None
    if not (0.0 < r < 1.0):
        raise ValueError(f"risk must be in (0, 1), got {risk!r}")
    b = _check_beta(beta)
    e = _check_int("dim", dim, 0)
    n_cap = _check_int("n_max", n_max, e + 1)
    tol = float(tolerance)
    if not tol >= 0.0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    target = r + tol

    def ok(n: int) -> bool:
        return _a_posteriori(n, e, b) <= target

    lo = e  # invariant: lo fails (or is the infeasible N = dim)
    hi = e + 1
    step = 1
    while not ok(hi):
        lo = hi
        if hi >= n_cap:
            raise ValueError(
                f"n_max ({n_cap} samples) does not reach risk {r} "
                f"(eps_upper({n_cap}, k={e}) = {_a_posteriori(n_cap, e, b):.4g})")
        step *= 2
        hi = min(hi + step, n_cap)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def table_ii(beta: float = 0.05, dim: int = 50,
             tolerance: float = 0.0) -> list[tuple[float, int]]:
    """``[(risk, N)]`` for the paper's Table II risks 0.5, 0.4, 0.3, 0.2, 0.1, 0.05.

    Strict rule by default: equals the paper's column except 241 (paper:
    240) for risk 0.3.  No single tolerance reproduces the whole column:
    ``tolerance=1e-3`` gives 240 for 0.3 but also 367, 742, 1483 for 0.2,
    0.1, 0.05 (paper: 368, 750, 1513), whose strict values the paper keeps.
    """
    return [(risk, sample_count(risk, beta, dim, tolerance=tolerance))
            for risk, _ in PAPER_TABLE_II]


# --------------------------------------------------------------------------
# decision dimension
# --------------------------------------------------------------------------

def decision_dimension(n: int, structure: str = "full") -> int:
    """Number ``e`` of decision variables of the barrier, for state dim ``n``.

    * ``'paper'``: ``n**2 + 1`` -- the paper's count for ``b = x^T H x + d``
      (all ``n*n`` entries of ``H`` plus ``d``; Theorem 2's proof).  50 for
      ``n = 7``.
    * ``'full'``: ``n(n+1)/2 + n + 1`` -- this project's local form
      ``b(y) = y^T H y + g^T y + d`` with symmetric ``H`` (docs/method.md,
      "Local coordinates and a linear term").  36
      for ``n = 7``.
    * ``'diagonal'``: ``2n + 1`` -- diagonal ``H`` plus ``g`` and ``d``.  15
      for ``n = 7``.

    The a-priori sample count keeps the paper's ``e = 50`` as its default:
    the bound ``eps_upper(N, k=e)`` grows with ``e``, so 50 is conservative
    (more samples) relative to the honest 36, and it is what Table II uses.
    """
    n = _check_int("n", n, 1)
    if structure == "paper":
        return n * n + 1
    if structure == "full":
        return n * (n + 1) // 2 + n + 1
    if structure == "diagonal":
        return 2 * n + 1
    raise ValueError(
        f"structure must be 'paper', 'full' or 'diagonal', got {structure!r}")


# --------------------------------------------------------------------------
# report for the CLI (`cbf-filter samples`)
# --------------------------------------------------------------------------

def format_report(risk: float, beta: float, dim: int, tolerance: float = 0.0) -> str:
    """Text for ``cbf-filter samples --risk EPS --beta B [--dim E]``.

    States the sample count ``N``, ``eps_lower`` and ``eps_upper`` at
    ``k = dim`` for that ``N``, and the one-line interpretation of Theorem 2.
    """
    N = sample_count(risk, beta, dim, tolerance=tolerance)
    lo, up = violation_bounds(N, dim, beta)
    conf = 1.0 - float(beta)
    lines = [
        f"risk target eps = {float(risk):g}, confidence beta = {float(beta):g}, "
        f"decision dimension e = {dim}"
        + (f", tolerance = {tolerance:g}" if tolerance else ""),
        f"samples N = {N}",
        f"at k = e = {dim} support constraints: "
        f"eps_lower = {lo:.4f}, eps_upper = {up:.4f}",
        f"with probability >= 1-beta = {conf:g} the violation probability is "
        f"<= eps_upper = {up:.4f} (at least {100.0 * (1.0 - up):.1f} % safe)",
    ]
    return "\n".join(lines)
