"""SCB-QP: the exact one-cone form (Clarabel) and the linear form (OSQP)."""
import numpy as np
import pytest

from cbf_filter.core.methods.qp import ExactBarrierQP, LinearQP, joint_bounds

N = 7


def _barrier(rng, d=0.3):
    A = rng.standard_normal((N, N))
    P = A @ A.T / N + 0.05 * np.eye(N)
    H = -P / np.linalg.norm(P)
    g = rng.standard_normal(N) * 0.3
    return H, g, d


def _b(H, g, d, v):
    return d + g @ v + v @ H @ v


@pytest.mark.parametrize("seed", range(8))
def test_exact_meets_box_and_cone(seed):
    rng = np.random.default_rng(seed)
    H, g, d = _barrier(rng, d=rng.uniform(0.01, 0.5))
    vmax = np.full(N, 1.3)
    lo, hi = -vmax, vmax * rng.uniform(0.3, 1.0, N)
    u_nom = rng.uniform(-3, 3, N)
    alpha, gamma = 0.01 / 0.036, 1.0
    qp = ExactBarrierQP(N)
    r = qp.solve(u_nom, lo, hi, H, g, d, alpha, gamma)
    assert r.ok, r.status
    u = r.u
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    assert _b(H, g, d, alpha * u) >= (1 - gamma) * d - 1e-6
    # optimality: no feasible point on the segment to u_nom's projection is closer
    assert np.linalg.norm(u - u_nom) <= np.linalg.norm(np.clip(0 * u_nom, lo, hi) - u_nom) + 1e-6 \
        or _b(H, g, d, 0 * u) < (1 - gamma) * d


def test_exact_equals_nominal_when_inactive():
    rng = np.random.default_rng(1)
    H, g, d = _barrier(rng, d=0.5)
    lo, hi = np.full(N, -1.0), np.full(N, 1.0)
    alpha = 0.1
    u_nom = 0.05 * g / np.linalg.norm(g)  # a small step up the barrier
    assert _b(H, g, d, alpha * u_nom) > 0.5 * d
    qp = ExactBarrierQP(N)
    for gamma in (1.0, 0.5):
        r = qp.solve(u_nom, lo, hi, H, g, d, alpha, gamma)
        assert r.ok
        np.testing.assert_allclose(r.u, u_nom, atol=1e-6)


def test_exact_active_row_binds():
    rng = np.random.default_rng(2)
    H, g, d = _barrier(rng, d=0.05)
    lo, hi = np.full(N, -1.3), np.full(N, 1.3)
    alpha, gamma = 1.0, 1.0
    u_nom = -1.3 * g / np.linalg.norm(g) * 3  # straight down the barrier, clipped
    u_nom = np.clip(u_nom, lo, hi)
    assert _b(H, g, d, alpha * u_nom) < 0
    r = ExactBarrierQP(N).solve(u_nom, lo, hi, H, g, d, alpha, gamma)
    assert r.ok
    assert abs(_b(H, g, d, alpha * r.u)) < 1e-5  # on the boundary of B
    assert not np.allclose(r.u, u_nom)


def test_exact_infeasible_is_a_status():
    H = -0.5 * np.eye(N)
    qp = ExactBarrierQP(N)
    r = qp.solve(np.zeros(N), -np.ones(N), np.ones(N), H, np.zeros(N), -1.0, 1.0, 0.5)
    assert not r.ok and r.u is None and "unreachable" in r.status
    r = qp.solve(np.zeros(N), -np.ones(N), np.ones(N), np.eye(N), np.zeros(N), 1.0, 1.0, 1.0)
    assert not r.ok and "negative definite" in r.status
    # B exists but cannot be reached within the box (far from the state)
    g = np.zeros(N)
    g[0] = 4.0
    H = -np.eye(N)
    r = qp.solve(np.zeros(N), -0.01 * np.ones(N), 0.01 * np.ones(N), H, g, -3.0, 1.0, 1.0)
    assert not r.ok
    assert qp.solve(np.zeros(N), -np.ones(N), np.ones(N), H, g, 0.2, 1.0, 1.0).ok


@pytest.mark.parametrize("seed", range(5))
def test_linear_rows_satisfied(seed):
    rng = np.random.default_rng(seed)
    k = 6
    G = rng.standard_normal((k, N))
    c = rng.uniform(-1.0, 0.2, k)
    lo, hi = np.full(N, -1.5), np.full(N, 1.5)
    u_nom = rng.uniform(-3, 3, N)
    qp = LinearQP(N, 8)
    r = qp.solve(u_nom, lo, hi, G, c)
    assert r.ok, r.status
    assert np.all(G @ r.u >= c - 1e-5)
    assert np.all(r.u >= lo) and np.all(r.u <= hi)
    # inactive rows: the nominal inside the box comes back
    u_in = np.zeros(N)
    r2 = qp.solve(u_in, lo, hi, G, np.full(k, -10.0))
    np.testing.assert_allclose(r2.u, u_in, atol=1e-6)


def test_linear_infeasible_is_a_status():
    qp = LinearQP(N, 2)
    G = np.zeros((1, N))
    G[0, 0] = 1.0
    r = qp.solve(np.zeros(N), -np.ones(N), np.ones(N), G, np.array([5.0]))
    assert not r.ok and r.u is None
    assert qp.solve(np.zeros(N), -np.ones(N), np.ones(N), G, np.array([0.5])).ok


def test_joint_bounds():
    vmax = np.ones(3)
    lo, hi = joint_bounds(np.array([0.0, 0.95, -2.0]), np.full(3, -1.0), np.full(3, 1.0), vmax, 10.0)
    np.testing.assert_allclose(hi[:2], [1.0, 0.5])
    np.testing.assert_allclose(lo[:2], [-1.0, -1.0])
    assert lo[2] <= hi[2] and lo[2] >= 0  # beyond the lower limit: driven back


def test_soft_rows_always_give_a_command():
    """Two rows that no command meets together (a link pulled apart): the
    hard QP reports infeasible, the soft one returns the least-squares
    compromise inside the box; feasible rows are met as the hard QP does."""
    from cbf_filter.core.methods.qp import SoftLinearQP

    g = np.zeros(N)
    g[0] = 1.0
    G = np.vstack([g, -g])
    c = np.array([0.5, 0.5])  # u0 >= 0.5 and -u0 >= 0.5
    lo, hi = -np.ones(N), np.ones(N)
    u_nom = np.full(N, 0.3)
    assert not LinearQP(N, 4).solve(u_nom, lo, hi, G, c).ok
    soft = SoftLinearQP(N, 4)
    r = soft.solve(u_nom, lo, hi, G, c)
    assert r.ok and np.all(r.u >= lo) and np.all(r.u <= hi)
    assert abs(r.u[0]) < 1e-2  # both rows short by the same amount
    np.testing.assert_allclose(r.u[1:], u_nom[1:], atol=1e-3)  # the rest follows the nominal
    # feasible rows: the same command as the hard QP (up to the tie-break weight)
    c2 = np.array([0.5, -1.0])
    hard = LinearQP(N, 4).solve(u_nom, lo, hi, G, c2)
    r2 = soft.solve(u_nom, lo, hi, G, c2)
    assert hard.ok and r2.ok
    np.testing.assert_allclose(r2.u, hard.u, atol=2e-3)
    assert r2.u[0] >= 0.5 - 2e-3


def test_soft_rows_never_trade_a_pair_outside_its_margin():
    """A pair inside its margin asks for more than the box gives (u0 ≥ 2);
    another pair outside its margin may close at most at its rate (u0 ≤ 0.1,
    c ≤ 0): that row stays hard, so the least-squares step away stops at 0.1
    instead of driving the second pair through its margin. Infeasible only
    when the box excludes zero."""
    from cbf_filter.core.methods.qp import SoftLinearQP

    g = np.zeros(N)
    g[0] = 1.0
    G = np.vstack([g, -g])
    c = np.array([2.0, -0.1])  # u0 >= 2 (soft), -u0 >= -0.1 (hard)
    lo, hi = -np.ones(N), np.ones(N)
    u_nom = np.zeros(N)
    soft = SoftLinearQP(N, 4)
    r = soft.solve(u_nom, lo, hi, G, c)
    assert r.ok and r.u[0] == pytest.approx(0.1, abs=2e-3)
    c_all_soft = np.array([2.0, 0.05])  # both inside their margins: a compromise
    r = soft.solve(u_nom, lo, hi, G, c_all_soft)
    assert r.ok and 0.1 < r.u[0] < 1.0
    r = soft.solve(u_nom, lo, hi, G, c)  # the slot bounds are reset between solves
    assert r.ok and r.u[0] == pytest.approx(0.1, abs=2e-3)


@pytest.mark.parametrize("seed", range(6))
def test_exact_shortcut_when_the_clipped_nominal_is_feasible(seed):
    """Without a solve, clip(u_nom) is returned exactly when it meets the
    barrier row, and it is the optimum the cone solver finds (to its
    tolerance); a clipped nominal outside B still goes to the solver."""
    rng = np.random.default_rng(10 + seed)
    H, g, d = _barrier(rng, d=rng.uniform(0.05, 0.5))
    lo, hi = np.full(N, -1.0), np.full(N, 1.0) * rng.uniform(0.2, 1.0, N)
    alpha, gamma = 1.0, rng.uniform(0.3, 1.0)
    qp, solver = ExactBarrierQP(N), ExactBarrierQP(N)
    solver.shortcut = False
    hits = 0
    for _ in range(20):
        u_nom = rng.uniform(-3, 3, N) * rng.choice([0.05, 1.0])
        r = qp.solve(u_nom, lo, hi, H, g, d, alpha, gamma)
        assert r.ok
        box = np.clip(u_nom, lo, hi)
        if _b(H, g, d, alpha * box) >= (1 - gamma) * d:
            hits += 1
            np.testing.assert_array_equal(r.u, box)
            assert "nominal" in r.status
            # no farther from u_nom than the interior-point optimum (which
            # stops 1e-6..1e-5 short of an active bound)
            ref = solver.solve(u_nom, lo, hi, H, g, d, alpha, gamma)
            assert np.linalg.norm(r.u - u_nom) <= np.linalg.norm(ref.u - u_nom) + 1e-12
            np.testing.assert_allclose(r.u, ref.u, atol=1e-4)
        else:
            assert "nominal" not in r.status
            assert _b(H, g, d, alpha * r.u) >= (1 - gamma) * d - 1e-6
    assert 0 < hits < 20


@pytest.mark.parametrize("seed", range(6))
def test_exact_projection_is_the_cone_solvers_optimum(seed):
    """When the nominal's projection onto the barrier's ellipsoid lies in the
    box it is returned without a solve: on the ellipsoid's boundary (to
    rounding), the cone solver's optimum to its tolerance and no farther from
    the nominal; a projection outside the box still goes to the solver."""
    from cbf_filter.core.methods.qp import ellipsoid_projection

    rng = np.random.default_rng(30 + seed)
    H, g, d = _barrier(rng, d=rng.uniform(0.05, 0.5))
    alpha, gamma = rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0)
    qp, solver = ExactBarrierQP(N), ExactBarrierQP(N)
    solver.projection = False
    projected = boxed = 0
    for _ in range(40):
        lo, hi = -rng.uniform(0.1, 4.0, N), rng.uniform(0.1, 4.0, N)
        u_nom = rng.uniform(-4, 4, N)
        r, ref = qp.solve(u_nom, lo, hi, H, g, d, alpha, gamma), solver.solve(
            u_nom, lo, hi, H, g, d, alpha, gamma)
        assert r.ok and ref.ok and "projection" not in ref.status
        u_p = ellipsoid_projection(u_nom, -H, g, gamma * d, alpha)
        if "nominal" in r.status:
            continue
        assert u_p is not None
        inside = bool(np.all(u_p >= lo) and np.all(u_p <= hi))
        assert ("projection" in r.status) == inside
        if inside:
            projected += 1
            np.testing.assert_array_equal(r.u, u_p)
            v = alpha * r.u
            assert abs(_b(H, g, d, v) - (1 - gamma) * d) <= 1e-12  # on the boundary
            # (the interior-point optimum stops ~1e-5 inside an active cone)
            np.testing.assert_allclose(r.u, ref.u, atol=1e-4)
            assert np.linalg.norm(r.u - u_nom) <= np.linalg.norm(ref.u - u_nom) + 1e-12
        else:
            boxed += 1
    assert projected and boxed
