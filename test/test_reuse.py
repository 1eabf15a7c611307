"""Keeping the barrier across ticks (reuse_barrier): the reframed barrier is
the same function, the S-procedure cap keeps it inside the ball, the refit
is the exact minimum with few exact queries, and in closed loop a kept tick
has support 1, passes the nominal, and repeats exactly in a fresh filter
given the barrier it kept (what a tick record carries)."""
from pathlib import Path

import numpy as np
import pytest

from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
from cbf_filter.core.methods.barrier import QuadraticBarrier
from cbf_filter.core.methods.reuse import reframe, refit_d, sprocedure_cap
from cbf_filter.core.methods.risk import a_posteriori_bound
from cbf_filter.core.obstacles.scene import load_scene
from cbf_filter.core.robot.model import Robot

ROOT = Path(__file__).resolve().parent.parent
Q0 = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
Q1 = np.array([0.9, 0.6, 3.14, -1.8, 0.0, 0.96, 1.57])
DT = 0.01


def _random_barrier(rng, n=7, g_scale=0.3):
    A = rng.standard_normal((n, n))
    H = -(A @ A.T / n + 0.05 * np.eye(n))
    H /= max(1.0, float(np.linalg.norm(H)))
    return QuadraticBarrier(H, g_scale * rng.standard_normal(n), 0.2, rng.standard_normal(n),
                            0.4, 0.05)


def _unit_sphere(rng, k, n=7):
    Y = rng.standard_normal((k, n))
    return Y / np.linalg.norm(Y, axis=1, keepdims=True)


def test_reframed_barrier_is_the_same_function():
    rng = np.random.default_rng(0)
    B = _random_barrier(rng)
    center, radius, scale = B.center + 0.1 * rng.standard_normal(7), 0.31, 0.02
    H, g, d = reframe(B, center, radius, scale)
    Y = rng.uniform(-1, 1, (50, 7))
    mine = scale * (np.einsum("ij,jk,ik->i", Y, H, Y) + Y @ g + d)
    np.testing.assert_allclose(mine, B.value(center + radius * Y), rtol=1e-12, atol=1e-14)
    assert np.array_equal(reframe(B, B.center, B.radius, B.scale)[0], B.H)


def _exterior_max(H, g):
    """max of yᵀHy + gᵀy over ‖y‖ ≥ 1 (H ≺ 0): the peak −H⁻¹g/2 when it lies
    outside the ball, else on the sphere (y = (μI − H)⁻¹g/2 with μ > λmax(H)
    and ‖y‖ = 1, found by bisection)."""
    n = len(g)
    peak = np.linalg.solve(-2.0 * H, g)
    if np.linalg.norm(peak) >= 1.0:
        return float(peak @ H @ peak + g @ peak)
    lo = float(np.linalg.eigvalsh(H)[-1]) + 1e-12
    hi = lo + 10.0 + float(np.linalg.norm(g))
    for _ in range(200):
        mu = 0.5 * (lo + hi)
        y = np.linalg.solve(mu * np.eye(n) - H, g / 2)
        lo, hi = (mu, hi) if np.linalg.norm(y) > 1 else (lo, mu)
    return float(y @ H @ y + g @ y)


@pytest.mark.parametrize("seed,g_scale", [(0, 0.3), (1, 0.3), (2, 0.05), (3, 0.05)])
def test_sprocedure_cap_keeps_the_barrier_inside_the_ball_and_is_tight(seed, g_scale):
    """With d = cap the LMI holds at some σ ≥ ε (b ≤ 0 outside the ball), and
    the cap is close to the exact bound −max_{‖y‖≥1}(yᵀHy + gᵀy) (the S-lemma:
    lossless for one quadratic constraint), less what σ ≥ ε = 1e-4 costs."""
    rng = np.random.default_rng(seed)
    B = _random_barrier(rng, g_scale=g_scale)  # (0.05: the peak inside the ball)
    H, g, eps = B.H, B.g, 1e-4
    cap = sprocedure_cap(H, g, eps)
    exact = -_exterior_max(H, g)
    # σ ≥ ε costs up to ε·‖peak‖² below the bound at σ = 0 (dφ/dσ = 1 − ‖peak(σ)‖²)
    slack = eps * (1.0 + float(np.linalg.norm(np.linalg.solve(-2.0 * H, g))) ** 2) + 1e-4
    assert exact - slack <= cap <= exact + 1e-12
    Y = _unit_sphere(rng, 20000)
    assert (np.einsum("ij,jk,ik->i", Y, H, Y) + Y @ g + cap).max() <= 1e-9
    n = len(g)
    best = -np.inf
    for s in np.linspace(eps, float(np.linalg.eigvalsh(-H)[0]) * (1 - 1e-9), 4000):
        M = np.block([[-H - s * np.eye(n), -g[:, None] / 2],
                      [-g[None, :] / 2, np.array([[s - cap]])]])
        best = max(best, float(np.linalg.eigvalsh(M)[0]))
    assert best >= -1e-9
    assert sprocedure_cap(-1e-5 * np.eye(n), g, eps) == -np.inf  # flatter than ε: no cap


def test_refit_is_the_exact_minimum_and_refines_only_what_can_decide_it():
    rng = np.random.default_rng(3)
    B = _random_barrier(rng)
    H, g = B.H, B.g
    Y = rng.uniform(-1, 1, (400, 7)) / np.sqrt(7)
    truth = rng.uniform(0.05, 1.0, 400)
    known = rng.uniform(size=400) < 0.3
    lower = np.where(known, truth, truth - rng.uniform(0.0, 0.5, 400))
    asked = []

    def refine(idx):
        asked.extend(idx.tolist())
        return truth[idx]

    cap = sprocedure_cap(H, g, 1e-4)
    d, refined = refit_d(H, g, cap, Y, lower.copy(), known, 0.9, refine)
    slack = truth - (np.einsum("ij,jk,ik->i", Y, H, Y) + Y @ g)
    assert d == min(cap, 0.9, float(slack.min()))
    assert refined == len(asked) == len(set(asked)) < 400 - known.sum()
    assert not known[asked].any()


def test_barrier_vector_round_trip():
    B = _random_barrier(np.random.default_rng(1))
    C = QuadraticBarrier.from_vector(B.to_vector())
    assert C is not None and np.array_equal(C.H, B.H) and np.array_equal(C.g, B.g)
    assert (C.d, C.radius, C.scale) == (B.d, B.radius, B.scale)
    assert np.array_equal(C.center, B.center)
    assert QuadraticBarrier.from_vector(np.full(66, np.nan)) is None
    assert QuadraticBarrier.from_vector(np.zeros(5)) is None


def _loop(robot, scene, cfg, ticks=300):
    f = SafetyFilter(robot, scene, cfg)
    q, rows = Q0.copy(), []
    for k in range(ticks):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        r = f.step(q, u_nom, k * DT)
        rows.append((q.copy(), u_nom, k * DT, r))
        q = q + r.u * DT
    return f, rows


def test_kept_ticks_have_support_one_pass_the_nominal_and_replay_exactly():
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "one_ball.yaml")
    cfg = FilterConfig(method="sampled_cbf", seed=5)
    f, rows = _loop(robot, scene, cfg)
    kept = [row for row in rows if row[3].kept]
    built = [row for row in rows if row[3].path == "constructed" and not row[3].kept]
    assert kept and built and f.kept == len(kept)
    N, beta = f.samples, cfg.beta
    for q, u_nom, _t, r in kept:
        assert r.support == 1 and r.risk_bound == a_posteriori_bound(N, 1, beta)
        assert np.array_equal(r.u, np.clip(u_nom, -robot.velocity, robot.velocity))
        assert r.kept_from is not None and r.barrier_value > 0.0
        assert r.end_h >= cfg.verify_fraction * cfg.margin
        assert r.barrier.value(q + r.u * r.horizon) >= 0.0  # (γ = 1: the step stays in B)
    for q, u_nom, t, r in kept[:: max(1, len(kept) // 4)]:
        fresh = SafetyFilter(robot, scene, cfg)
        fresh.offer_barrier(r.kept_from)
        again = fresh.step(q, u_nom, t)
        assert again.kept and np.array_equal(again.u, r.u)
        assert np.array_equal(again.barrier.to_vector(), r.barrier.to_vector())
        plain = SafetyFilter(robot, scene, cfg).step(q, u_nom, t)  # offered nothing: it builds
        assert plain.path == "constructed" and not plain.kept
    # Off: every constructed tick builds.
    f_off, rows_off = _loop(robot, scene, FilterConfig(method="sampled_cbf", seed=5,
                                                       reuse_barrier=False))
    assert f_off.kept == 0 and not any(r.kept for *_, r in rows_off)
