"""Property tests of ``SafetyFilter.step`` (hypothesis) on random scenes.

Scenes: one to three spheres or boxes placed next to a random link of the
Gen3 at a random configuration, then shifted along their offset direction so
that their clearance to the arm is a chosen value (a few cm down to
penetration), so that all three paths (fast, constructed, fallback) occur.

Properties (issue 7, "Properties"):

(a) path 'constructed' (sampled_cbf, exact form): the barrier condition
    ``b(q + u·dt) ≥ (1 − γ)·b(q)`` holds within the solver tolerance, and
    ``u`` lies in the velocity box and in the position-limit rows;
(b) path 'fast' with the nominal inside the bounds: ``u`` is the nominal,
    bit for bit;
(c) two filters with the same seed fed the same inputs give identical outputs;
(d) a nominal that the tick's barrier allows (strictly) is returned unchanged
    up to the QP's tolerance;
(e) any input at all (NaN, ±Inf, huge, wrong length, empty): a finite command
    within the velocity limits, never an exception;
(f) robot already in collision (h < 0): the filter stops, or its command
    does not decrease the clearance (sampled_cbf: true h one tick later;
    linearized_sdf: every penetrating pair's linearised rate ≥ 0).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, example, given, note, settings
from hypothesis import strategies as st

from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.paths import default_urdf
from cbf_filter.core.methods.qp import joint_bounds
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
from cbf_filter.core.obstacles.scene import scene_from_dict

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# Tolerances, in the units of the quantity checked.
BARRIER_TOL = 1e-6  # m of barrier value (Clarabel gap/feasibility 1e-8 in normalised units)
BOX_TOL = 1e-9  # rad/s (the filter clips to the bounds)
UNCHANGED_TOL = 1e-5  # rad/s, ‖u − u_nom‖ for an allowed nominal


_ROBOT: Robot | None = None


def _robot() -> Robot:
    global _ROBOT
    if _ROBOT is None:
        _ROBOT = Robot.from_file(default_urdf())
    return _ROBOT


def _q_box(r: Robot) -> tuple[np.ndarray, np.ndarray]:
    lo = np.where(np.isfinite(r.lower), r.lower, -math.pi)
    hi = np.where(np.isfinite(r.upper), r.upper, math.pi)
    return lo, hi


unit = st.floats(0.0, 1.0, allow_nan=False, allow_infinity=False)
signed = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


def spread(a: float, b: float) -> st.SearchStrategy[float]:
    """Values spread over [a, b] (hypothesis' floats favour the end points)."""
    return st.integers(0, 997).map(lambda k: a + (b - a) * ((k * 0.6180339887) % 1.0))


_SELF: DistanceModel | None = None


@st.composite
def configurations(draw, self_clearance: float = 0.01) -> np.ndarray:
    """Joint angles spread over the limits (±π for continuous joints), with
    at least ``self_clearance`` between the arm's own bodies (most draws)."""
    global _SELF
    r = _robot()
    if _SELF is None:
        _SELF = DistanceModel(r)
    lo, hi = _q_box(r)
    f = np.array(draw(st.lists(spread(0.02, 0.98), min_size=r.n, max_size=r.n)))
    q = lo + f * (hi - lo)
    assume(_SELF.h(q) >= self_clearance)
    return q


@st.composite
def layouts(draw, q: np.ndarray, clearance=st.floats(-0.03, 0.04)) -> dict:
    """1–3 spheres/boxes, each next to a random moving link at ``q`` with the
    drawn clearance (approximately: three Newton-like shifts along the offset)."""
    r = _robot()
    links = [b.link for b in r.bodies if b.joint >= 0]
    obstacles = []
    for i in range(draw(st.integers(1, 3))):
        link = draw(st.sampled_from(links))
        n = np.array(draw(st.lists(signed, min_size=3, max_size=3)))
        if np.linalg.norm(n) < 0.1:
            n = np.array([0.0, 0.0, 1.0])
        n = n / np.linalg.norm(n)
        if draw(st.booleans()):
            R = draw(st.floats(0.02, 0.12))
            ob = {"name": f"o{i}", "shape": "sphere", "radius": R}
            reach = R
        else:
            size = draw(st.lists(st.floats(0.03, 0.3), min_size=3, max_size=3))
            rpy = draw(st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3))
            ob = {"name": f"o{i}", "shape": "box", "size": size, "rpy": rpy}
            reach = 0.5 * min(size)
        obstacles.append(place(q, link, n, reach, ob, draw(clearance)))
    return {"obstacles": obstacles}


def place(q: np.ndarray, link: str, n: np.ndarray, reach: float, ob: dict, target: float) -> dict:
    """Set ``ob['position']`` on the ray from ``link``'s origin along ``n`` so
    that the obstacle's clearance to the arm at ``q`` is about ``target`` (m)."""
    r = _robot()
    c = np.array(r.frame_placement(q, link).translation) + n * (reach + 0.08)
    for _ in range(3):
        ob["position"] = c.tolist()
        dm = DistanceModel(r, _geoms(scene_from_dict({"obstacles": [ob]})))
        d = dm.pair_distances(q)
        d_obs = min(v for v, pr in zip(d, dm.pairs) if pr.kind == "obstacle")
        c = c + n * (target - d_obs)
    ob["position"] = c.tolist()
    return ob


def _geoms(scene):
    from cbf_filter.core.filter.safety_filter import obstacle_geometries

    return obstacle_geometries(scene)


def _nominal(draw, r: Robot) -> np.ndarray:
    f = np.array(draw(st.lists(st.floats(-1.5, 1.5), min_size=r.n, max_size=r.n)))
    return f * r.velocity


def _bounds(filt: SafetyFilter, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, r = filt.config, filt.robot
    return joint_bounds(q, r.lower + c.joint_limit_margin, r.upper - c.joint_limit_margin,
                        filt.vmax, min(c.joint_limit_gain, c.rate_hz))


def _gamma(filt: SafetyFilter) -> float:
    return min(1.0, filt.config.kappa * filt.config.dt)


def _check_command(filt: SafetyFilter, res, q: np.ndarray) -> None:
    u = res.u
    assert u.shape == (filt.robot.n,)
    assert np.all(np.isfinite(u)), res
    assert np.all(np.abs(u) <= filt.vmax + BOX_TOL), (u, filt.vmax)


@st.composite
def scenes_and_states(draw, clearance=spread(-0.01, 0.03)):
    q = draw(configurations())
    layout = draw(layouts(q, clearance))
    r = _robot()
    return q, layout, _nominal(draw, r)


# ----------------------------------------------------------------------- (a) (b)
@settings(max_examples=60, **SETTINGS)
@given(data=scenes_and_states(spread(0.0, 0.02)), form=st.sampled_from(["exact", "linear"]))
def test_constructed_command_satisfies_barrier_box_and_limits(data, form):
    q, layout, u_nom = data
    r = _robot()
    filt = SafetyFilter(r, scene_from_dict(layout), FilterConfig(barrier_form=form))
    res = filt.step(q, u_nom)
    note(f"path={res.path} reason={res.reason} h={res.h}")
    event(f"path {res.path}")
    _check_command(filt, res, q)
    lo, hi = _bounds(filt, q)
    if res.path == "constructed":
        assert np.all(res.u >= lo - BOX_TOL) and np.all(res.u <= hi + BOX_TOL)
        B = res.barrier
        assert B is not None
        dt, gamma = filt.config.dt, _gamma(filt)
        after, now = B.value(q + res.u * dt), B.value(q)
        assert after >= (1.0 - gamma) * now - BARRIER_TOL, (after, now, gamma)
    elif res.path == "fast":
        # (b) the fast path clips only to the bounds; inside them it is the nominal
        assert np.array_equal(res.u, np.clip(u_nom, lo, hi))
        if np.all(u_nom >= lo) and np.all(u_nom <= hi):
            assert np.array_equal(res.u, u_nom)
            assert not res.modified
    else:
        assert res.path == "fallback"
        assert np.array_equal(res.u, np.zeros(r.n)) and res.reason


@settings(max_examples=30, **SETTINGS)
@given(q=configurations(), data=st.data())
def test_fast_path_returns_nominal_untouched(q, data):
    """(b) in a scene whose obstacles are far away (self pairs only can bind)."""
    r = _robot()
    layout = data.draw(layouts(q, spread(0.15, 0.4)))
    filt = SafetyFilter(r, scene_from_dict(layout))
    lo, hi = _bounds(filt, q)
    frac = np.array(data.draw(st.lists(unit, min_size=r.n, max_size=r.n)))
    u_nom = lo + frac * (hi - lo)  # inside the bounds
    res = filt.step(q, u_nom)
    note(f"path={res.path} reason={res.reason} h={res.h}")
    event(f"path {res.path}")
    assume(res.path == "fast")
    assert np.array_equal(res.u, u_nom)
    assert not res.modified


# ----------------------------------------------------------------------- (c)
@settings(max_examples=30, **SETTINGS)
@given(data=scenes_and_states(), seed=st.integers(0, 2**31 - 1),
       method=st.sampled_from(["sampled_cbf", "linearized_sdf"]))
def test_deterministic_for_fixed_seed(data, seed, method):
    q, layout, u_nom = data
    r = _robot()
    cfg = FilterConfig(seed=seed, method=method)
    f1 = SafetyFilter(r, scene_from_dict(layout), cfg)
    f2 = SafetyFilter(r, scene_from_dict(layout), cfg)
    qs = [q, q + 0.01 * f1.vmax * f1.config.dt, q]
    for k, qk in enumerate(qs):
        a, b = f1.step(qk, u_nom, 0.01 * k), f2.step(qk, u_nom, 0.01 * k)
        assert a.path == b.path and a.reason == b.reason
        assert np.array_equal(a.u, b.u)
        assert (a.h == b.h) or (math.isnan(a.h) and math.isnan(b.h))


# ----------------------------------------------------------------------- (d)
@settings(max_examples=40, **SETTINGS)
@given(data=scenes_and_states(spread(0.0035, 0.015)), t=st.floats(0.0, 0.95),
       form=st.sampled_from(["exact", "linear"]))
def test_allowed_nominal_is_not_changed(data, t, form):
    """Filter A (seed s) constructs a barrier B and a command u*. A nominal
    strictly inside B's condition and the bounds (t·u*, by concavity of b when
    b(q) > 0) whose end point is truly clear is given to filter B (same seed
    → same samples, same B): it must come back unchanged within the QP
    tolerance. The ball is fixed
    (min_ball_scale = 1): with the speed-scaled ball a slower nominal gets a
    smaller ball and so a different barrier. So is the objective (``state``,
    the paper's ``d``): the default ``nominal`` objective shapes B by the
    nominal itself; :func:`test_nominal_inside_its_own_barrier_is_unchanged`
    covers it."""
    q, layout, u_nom = data
    r = _robot()
    cfg = FilterConfig(barrier_form=form, min_ball_scale=1.0, objective="state")
    fa = SafetyFilter(r, scene_from_dict(layout), cfg)
    ra = fa.step(q, u_nom)
    event(f"path {ra.path}")
    assume(ra.path == "constructed")
    B = ra.barrier
    dt, gamma = fa.config.dt, _gamma(fa)
    lo, hi = _bounds(fa, q)
    u2 = t * ra.u
    slack = B.value(q + u2 * dt) - (1.0 - gamma) * B.value(q)
    note(f"b(q)={B.value(q)} slack={slack}")
    assume(slack > 1e-5)
    assume(np.all(u2 > lo + 1e-6) and np.all(u2 < hi - 1e-6))
    if form == "linear":
        # the linear form imposes a conservative row, not b itself: check it
        alpha = dt / B.radius
        lam = float(np.linalg.eigvalsh(-B.H).max())
        rho2 = float(np.sum((alpha * np.maximum(np.abs(lo), np.abs(hi))) ** 2))
        row = alpha * B.g @ u2 - (lam * rho2 - gamma * B.d)
        assume(row > 1e-5)
    # ... and its end point really is clear: the filter checks it exactly
    # (verify_fraction) and rebuilds B when the samples missed a violation.
    h_end = fa.distance.batch((q + u2 * dt)[None, :])[0]
    assume(h_end >= cfg.verify_fraction * cfg.margin + 1e-6)
    fb = SafetyFilter(r, scene_from_dict(layout), cfg)
    rb = fb.step(q, u2)
    assert rb.path in ("constructed", "fast")
    assert np.linalg.norm(rb.u - u2) <= UNCHANGED_TOL, (rb.u - u2, rb.reason)


_OWN_BARRIER_CASES: list[int] = []


@settings(max_examples=60, **SETTINGS)
@given(data=scenes_and_states(spread(0.0035, 0.015)), t=st.floats(0.05, 0.6))
def _nominal_inside_own_barrier(data, t):
    """Default filter (objective ``nominal``: B depends on the nominal). A slow
    nominal (``t`` × the drawn one) that the barrier built for it allows,
    strictly and within the bounds, with its end point clear, is returned
    unchanged within the QP tolerance."""
    q, layout, u_nom = data
    r = _robot()
    filt = SafetyFilter(r, scene_from_dict(layout), FilterConfig())
    u2 = t * u_nom
    res = filt.step(q, u2)
    assume(res.path == "constructed" and res.barrier is not None)
    B, dt, gamma = res.barrier, filt.config.dt, _gamma(filt)
    lo, hi = _bounds(filt, q)
    assume(np.all(u2 > lo + 1e-6) and np.all(u2 < hi - 1e-6))
    assume(B.value(q + u2 * dt) - (1.0 - gamma) * B.value(q) > 1e-5)
    assume(filt.distance.batch((q + u2 * dt)[None, :])[0] >= filt.config.margin + 1e-6)
    _OWN_BARRIER_CASES.append(1)
    assert np.linalg.norm(res.u - u2) <= UNCHANGED_TOL, (res.u - u2, res.reason)


def test_nominal_inside_its_own_barrier_is_unchanged():
    _OWN_BARRIER_CASES.clear()
    _nominal_inside_own_barrier()
    assert _OWN_BARRIER_CASES, "no example reached the check"


# ----------------------------------------------------------------------- (e)
wild = st.floats(allow_nan=True, allow_infinity=True, width=64)
anything = st.one_of(
    st.lists(wild, min_size=0, max_size=10),
    st.lists(st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]), min_size=7,
             max_size=7),
)


@settings(max_examples=60, **SETTINGS)
@given(q_raw=st.one_of(anything, configurations().map(list)), u_raw=anything)
def test_garbage_in_never_nan_never_over_limit(q_raw, u_raw):
    r = _robot()
    filt = _garbage_filter()
    before = filt.fallbacks
    res = filt.step(np.array(q_raw, dtype=float), np.array(u_raw, dtype=float))
    _check_command(filt, res, None)
    q_ok = len(q_raw) == r.n and all(math.isfinite(v) for v in q_raw)
    u_ok = len(u_raw) == r.n and all(math.isfinite(v) for v in u_raw)
    if not (q_ok and u_ok):
        assert res.path == "fallback" and np.array_equal(res.u, np.zeros(r.n))
        assert ("joint positions" in res.reason) or ("nominal command" in res.reason)
        assert filt.fallbacks == before + 1


_GF: SafetyFilter | None = None


def _garbage_filter() -> SafetyFilter:
    global _GF
    if _GF is None:
        _GF = SafetyFilter(_robot(), scene_from_dict(
            {"obstacles": [{"name": "ball", "shape": "sphere", "radius": 0.1,
                            "position": [0.4, 0.0, 0.4]}]}))
    return _GF


# ----------------------------------------------------------------------- (f)
@pytest.mark.parametrize("method", [
    "sampled_cbf",
    "linearized_sdf"])
@settings(max_examples=40, **SETTINGS)
@given(data=scenes_and_states(spread(-0.01, -0.0002)))
@example(data=(np.array([-3.01592895, -2.3136, -3.01592895, -2.5536, -3.01592895, -1.13005135,
                         -3.01592895]),
               {"obstacles": [
                   {"name": "o0", "shape": "sphere", "radius": 0.0625,
                    "position": [0.0, 0.0, 0.3991664837613732]},
                   {"name": "o1", "shape": "box", "size": [0.25, 0.25, 0.25], "rpy": [0, 0, 0],
                    "position": [0.0, 0.0, 0.4629912190756496]},
                   {"name": "o2", "shape": "box", "size": [0.25, 0.25, 0.25],
                    "rpy": [1.0, -2.0, 0.0], "position": [0.0, 0.0, -0.035951550587523765]}]},
               np.zeros(7)))
def test_in_collision_stops_or_increases_clearance(data, method):
    q, layout, u_nom = data
    r = _robot()
    filt = SafetyFilter(r, scene_from_dict(layout), FilterConfig(method=method))
    res = filt.step(q, u_nom)
    note(f"path={res.path} reason={res.reason} h={res.h}")
    event(f"path {res.path}")
    assume(res.h < 0)
    _check_command(filt, res, q)
    assert res.path != "fast"
    if res.path == "fallback":
        assert np.array_equal(res.u, np.zeros(r.n))
        return
    assert res.path == "constructed"
    dm = filt.distance
    if method == "linearized_sdf":
        d = dm.pair_distances(q)
        inside = np.flatnonzero(d < 0)
        _, G = dm.pair_gradients(q, inside)
        assert np.all(G @ res.u >= -1e-6), (G @ res.u, d[inside])
    else:
        h_next = dm.h(q + res.u * filt.config.dt)
        assert h_next >= res.h - 1e-4, (h_next, res.h)


# ----------------------------------------------------------- not vacuous
def test_fixed_scene_exercises_the_constructed_path():
    """The properties above are conditional on the path; this fixed case makes
    sure 'constructed' happens and satisfies (a) and (d) (no hypothesis)."""
    r = _robot()
    q = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
    ob = place(q, "bracelet_link", np.array([1.0, 0.0, 0.0]), 0.05,
               {"name": "ball", "shape": "sphere", "radius": 0.05}, 0.006)
    scene = {"obstacles": [ob]}
    filt = SafetyFilter(r, scene_from_dict(scene))
    toward = filt.distance.report(q)
    assert toward.h == pytest.approx(0.006, abs=1e-4)
    # the nominal drives every joint at its limit; one of the two signs closes the gap
    results = [filt.step(q, s * filt.vmax) for s in (1.0, -1.0)]
    constructed = [res for res in results if res.path == "constructed"]
    assert constructed, [(res.path, res.reason) for res in results]
    lo, hi = _bounds(filt, q)
    for res in constructed:
        B = res.barrier
        assert B.value(q + res.u * filt.config.dt) >= -BARRIER_TOL
        assert np.all(res.u >= lo - BOX_TOL) and np.all(res.u <= hi + BOX_TOL)
        assert res.modified
    # zero is allowed (b(q) = h − margin > 0): unchanged by a fresh same-seed filter
    # (with the speed-scaled ball a zero nominal gets the smallest ball, which
    # the Lipschitz bound may clear: the fast path, also unchanged)
    res0 = SafetyFilter(r, scene_from_dict(scene)).step(q, np.zeros(r.n))
    assert res0.path in ("constructed", "fast") and np.linalg.norm(res0.u) <= UNCHANGED_TOL
