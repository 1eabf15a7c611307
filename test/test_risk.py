"""Tests for cbf_filter.core.methods.risk: eq. (19), Theorem 2 bounds, Table II."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from cbf_filter.core.methods import risk as R

BETA = 0.05


# --------------------------------------------------------------------------
# exact reference for eq. (19)
# --------------------------------------------------------------------------

def f19_exact(xi: Fraction, N: int, k: int, beta: Fraction) -> Fraction:
    """Left-hand side of eq. (19) in exact rational arithmetic."""
    first = math.comb(N, k) * xi ** (N - k)
    s1 = sum(math.comb(i, k) * xi ** (i - k) for i in range(k, N))
    s2 = sum(math.comb(i, k) * xi ** (i - k) for i in range(N + 1, 4 * N + 1))
    return first - beta / (2 * N) * s1 - beta / (6 * N) * s2


def sign(x) -> int:
    return (x > 0) - (x < 0)


# --------------------------------------------------------------------------
# Table II and the quoted numbers
# --------------------------------------------------------------------------

def test_table_ii_strict_rule():
    got = dict(R.table_ii(beta=BETA, dim=50))
    paper = dict(R.PAPER_TABLE_II)
    assert set(got) == set(paper)
    for risk, n_paper in paper.items():
        if risk == 0.3:
            assert got[risk] == 241  # strict; the paper's 240 has eps_upper 0.3006
        else:
            assert got[risk] == n_paper, risk


def test_table_ii_entries_are_minimal():
    for risk, n in R.PAPER_TABLE_II:
        if risk == 0.3:
            n = 241
        assert R.violation_bounds(n, 50, BETA)[1] <= risk
        assert R.violation_bounds(n - 1, 50, BETA)[1] > risk


def test_risk_03_with_tolerance_gives_paper_240():
    eps_240 = R.violation_bounds(240, 50, BETA)[1]
    assert eps_240 == pytest.approx(0.3006, abs=1e-4)
    assert R.sample_count(0.3, BETA, 50) == 241
    assert R.sample_count(0.3, BETA, 50, tolerance=1e-3) == 240


def test_400_samples_at_least_81_percent_safe():
    eps_up = R.violation_bounds(400, 50, BETA)[1]
    assert eps_up == pytest.approx(0.184, abs=0.002)
    assert 1.0 - eps_up >= 0.81


def test_sample_count_defaults_and_honest_dimension():
    assert R.sample_count(0.2) == 368
    n36 = R.sample_count(0.2, BETA, dim=36)
    # e = 36 (this project's count) needs fewer samples than the paper's 50
    assert n36 < 368
    assert R.violation_bounds(n36, 36, BETA)[1] <= 0.2
    assert R.violation_bounds(n36 - 1, 36, BETA)[1] > 0.2


# --------------------------------------------------------------------------
# structure of the bounds
# --------------------------------------------------------------------------

def test_eps_upper_decreasing_in_N():
    ns = list(range(51, 1600, 13))
    ups = [R.violation_bounds(n, 50, BETA)[1] for n in ns]
    assert all(b < a for a, b in zip(ups, ups[1:]))
    # and for every consecutive N over the Table II range of the bisection
    ups = [R.a_posteriori_bound(n, 50, BETA) for n in range(51, 400)]
    assert np.all(np.diff(ups) < 0)


def test_eps_upper_increasing_in_k():
    N = 200
    ups = [R.violation_bounds(N, k, BETA)[1] for k in range(0, N)]
    assert np.all(np.diff(ups) > 0)
    lows = [R.violation_bounds(N, k, BETA)[0] for k in range(0, N)]
    assert np.all(np.diff(lows) >= 0)


@pytest.mark.parametrize("N,k", [(1, 0), (10, 0), (10, 9), (60, 5), (240, 50),
                                 (400, 50), (1513, 50), (300, 299), (2000, 3)])
def test_bounds_ordered_and_in_unit_interval(N, k):
    lo, up = R.violation_bounds(N, k, BETA)
    assert 0.0 <= lo <= up <= 1.0
    xl, xu = R.xi_roots(N, k, BETA)
    assert 0.0 < xl <= xu
    assert lo == pytest.approx(max(0.0, 1.0 - xu), abs=0.0)
    assert up == 1.0 - xl


@pytest.mark.parametrize("N,k", [(1, 0), (10, 0), (10, 9), (60, 5), (240, 50),
                                 (400, 50), (1513, 50), (300, 299), (2000, 3)])
@pytest.mark.parametrize("beta", [0.05, 1e-6, 0.5])
def test_roots_are_sign_changes(N, k, beta):
    xl, xu = R.xi_roots(N, k, beta)
    d = 1e-8
    assert R.f19_sign(max(xl - d, 0.0), N, k, beta) < 0
    assert R.f19_sign(xl + d, N, k, beta) > 0
    assert R.f19_sign(xu - d, N, k, beta) > 0
    assert R.f19_sign(xu + d, N, k, beta) < 0
    assert R.f19_sign(0.0, N, k, beta) < 0
    assert R.f19_sign(10.0 * xu + 1.0, N, k, beta) < 0


@pytest.mark.parametrize("N,k", [(60, 5), (400, 50), (30, 0), (30, 29)])
def test_exactly_two_sign_changes_on_dense_grid(N, k):
    xl, xu = R.xi_roots(N, k, BETA)
    grid = np.concatenate([np.linspace(0.0, 2.0 * xu, 2001),
                           np.geomspace(1e-9, 1e3, 500)])
    grid.sort()
    s = np.array([R.f19_sign(x, N, k, BETA) for x in grid])
    changes = np.count_nonzero(np.diff(s) != 0)
    assert changes == 2
    inside = (grid > xl + 1e-9) & (grid < xu - 1e-9)
    assert np.all(s[inside] > 0)
    assert np.all(s[~((grid >= xl - 1e-9) & (grid <= xu + 1e-9))] < 0)


# --------------------------------------------------------------------------
# independent exact-arithmetic cross-check
# --------------------------------------------------------------------------

@pytest.mark.parametrize("N,k", [(60, 5), (60, 0), (60, 59), (25, 12)])
def test_log_space_sign_matches_exact_fraction(N, k):
    beta = Fraction(1, 20)
    xl, xu = R.xi_roots(N, k, float(beta))
    points = [0.0, 0.1, 0.5, 0.9, 1.0, 1.1, 2.0, 5.0,
              xl - 1e-9, xl + 1e-9, 0.5 * (xl + xu), xu - 1e-9, xu + 1e-9]
    for x in points:
        if x < 0:
            continue
        exact = sign(f19_exact(Fraction(x), N, k, beta))
        assert R.f19_sign(x, N, k, float(beta)) == exact, x


def test_exact_root_location_N60_k5():
    """Pin both roots to 1e-10 with exact rational arithmetic only."""
    N, k, beta = 60, 5, Fraction(1, 20)
    xl, xu = R.xi_roots(N, k, float(beta))
    h = Fraction(1, 10 ** 10)
    assert f19_exact(Fraction(xl) - h, N, k, beta) < 0 < f19_exact(Fraction(xl) + h, N, k, beta)
    assert f19_exact(Fraction(xu) - h, N, k, beta) > 0 > f19_exact(Fraction(xu) + h, N, k, beta)


def test_log_poly19_value_matches_float_evaluation_small_N():
    """Where plain floats do not overflow, ln A - ln B agrees with them."""
    N, k = 40, 3
    for x in (0.3, 0.8, 0.95, 1.0, 1.02):
        a = math.comb(N, k) * x ** (N - k)
        b = (BETA / (2 * N) * sum(math.comb(i, k) * x ** (i - k) for i in range(k, N))
             + BETA / (6 * N) * sum(math.comb(i, k) * x ** (i - k)
                                   for i in range(N + 1, 4 * N + 1)))
        assert R.log_poly19(x, N, k, BETA) == pytest.approx(math.log(a) - math.log(b),
                                                            rel=1e-10, abs=1e-10)
    assert R.log_poly19(0.0, N, k, BETA) == -math.inf


def test_large_N_does_not_overflow():
    # C(4N, k) ~ 1e300+ here; the log-space evaluation must stay finite
    lo, up = R.violation_bounds(20000, 300, BETA)
    assert math.isfinite(lo) and math.isfinite(up)
    assert 0.0 < lo < up < 0.05


# --------------------------------------------------------------------------
# a-posteriori bound
# --------------------------------------------------------------------------

def test_a_posteriori_bound_values_and_cache():
    assert R.a_posteriori_bound(368, 50, BETA) == R.violation_bounds(368, 50, BETA)[1]
    assert R.a_posteriori_bound(368, 368, BETA) == 1.0
    # fewer support constraints -> tighter bound than the a-priori one
    assert R.a_posteriori_bound(368, 5, BETA) < 0.5 * R.a_posteriori_bound(368, 50, BETA)

    # The bound is cached per (N, k, β): repeated ticks with the same support
    # count read it back instead of solving (19) again (its cost: `cbf-filter bench --timing`).
    R._a_posteriori.cache_clear()
    v = R.a_posteriori_bound(368, 7, BETA)
    info0 = R._a_posteriori.cache_info()
    assert info0.misses == 1 and info0.currsize == 1
    n = 2000
    for _ in range(n):
        assert R.a_posteriori_bound(368, 7, BETA) == v
    info = R._a_posteriori.cache_info()
    assert info.hits == info0.hits + n and info.misses == 1


# --------------------------------------------------------------------------
# decision dimension and report
# --------------------------------------------------------------------------

def test_decision_dimension():
    assert R.decision_dimension(7, "paper") == 50
    assert R.decision_dimension(7) == 36
    assert R.decision_dimension(7, "full") == 36
    assert R.decision_dimension(7, "diagonal") == 15
    assert R.decision_dimension(2, "paper") == 5
    assert R.decision_dimension(2, "full") == 6


def test_format_report():
    text = R.format_report(0.2, 0.05, 50)
    assert "N = 368" in text
    lo, up = R.violation_bounds(368, 50, 0.05)
    assert f"{up:.4f}" in text and f"{lo:.4f}" in text
    assert "1-beta" in text and "violation probability" in text


# --------------------------------------------------------------------------
# input validation
# --------------------------------------------------------------------------

@pytest.mark.parametrize("call,name", [
    (lambda: R.violation_bounds(10, 10, BETA), "k"),
    (lambda: R.violation_bounds(10, 11, BETA), "k"),
    (lambda: R.violation_bounds(10, -1, BETA), "k"),
    (lambda: R.violation_bounds(0, 0, BETA), "N"),
    (lambda: R.violation_bounds(10.5, 2, BETA), "N"),
    (lambda: R.violation_bounds(10, 2.0, BETA), "k"),
    (lambda: R.violation_bounds(10, 2, 0.0), "beta"),
    (lambda: R.violation_bounds(10, 2, 1.0), "beta"),
    (lambda: R.violation_bounds(10, 2, -0.1), "beta"),
    (lambda: R.violation_bounds(10, 2, float("nan")), "beta"),
    (lambda: R.log_poly19(-0.5, 10, 2, BETA), "xi"),
    (lambda: R.sample_count(0.0), "risk"),
    (lambda: R.sample_count(1.0), "risk"),
    (lambda: R.sample_count(0.2, beta=1.5), "beta"),
    (lambda: R.sample_count(0.2, dim=-1), "dim"),
    (lambda: R.sample_count(0.2, tolerance=-1e-3), "tolerance"),
    (lambda: R.sample_count(0.01, n_max=500), "n_max"),
    (lambda: R.a_posteriori_bound(10, 11, BETA), "support_count"),
    (lambda: R.a_posteriori_bound(10, -1, BETA), "support_count"),
    (lambda: R.a_posteriori_bound(0, 0, BETA), "N"),
    (lambda: R.a_posteriori_bound(10, 1, 0.0), "beta"),
    (lambda: R.decision_dimension(0), "n"),
    (lambda: R.decision_dimension(7, "dense"), "structure"),
])
def test_bad_inputs_raise_value_error_naming_argument(call, name):
    with pytest.raises(ValueError) as exc:
        call()
    assert str(exc.value).split()[0] == name
