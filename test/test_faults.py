"""Fault injection (issue 7).

Part 1 — the core (``SafetyFilter.step``), through test hooks: construction
infeasible (a failed ``ConstructionResult``, NaN samples), an exception deep
in the method, OSQP failing (``LinearQP.force_failure``), the SOCP failing,
and a tick that overruns its period. In every failure: zero command, path
'fallback', a reason naming the fault, the fallback count goes up by one, and
the next normal tick is a normal tick again.

Part 2 — the running ``filter_node`` (real rclpy processes), below.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cbf_filter.construction import BarrierBuilder, ConstructionResult
from cbf_filter.distance import DistanceModel
from cbf_filter.paths import default_urdf
from cbf_filter.qp import ExactBarrierQP, QPResult
from cbf_filter.robot import Robot
from cbf_filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries
from cbf_filter.scene import scene_from_dict

Q0 = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.from_file(default_urdf())


@pytest.fixture(scope="module")
def near_scene(robot):
    """A ball 6 mm from the bracelet at Q0 (between the margin and the ball
    radius, so sampled_cbf has to build a barrier and linearized_sdf has rows)."""
    n = np.array([1.0, 0.0, 0.0])
    c = np.array(robot.frame_placement(Q0, "bracelet_link").translation) + 0.13 * n
    ob = {"name": "ball", "shape": "sphere", "radius": 0.05}
    for _ in range(4):
        ob["position"] = c.tolist()
        dm = DistanceModel(robot, obstacle_geometries(scene_from_dict({"obstacles": [ob]})))
        d = min(v for v, p in zip(dm.pair_distances(Q0), dm.pairs) if p.kind == "obstacle")
        c = c + n * (0.006 - d)
    ob["position"] = c.tolist()
    return {"obstacles": [ob]}


def _filter(robot, scene, **cfg) -> SafetyFilter:
    return SafetyFilter(robot, scene_from_dict(scene), FilterConfig(**cfg))


def _nominal(filt: SafetyFilter) -> np.ndarray:
    """A nominal that needs filtering at Q0 (full speed; sign chosen so the
    barrier is active)."""
    for s in (1.0, -1.0):
        u = s * 0.8 * filt.vmax
        ref = SafetyFilter(filt.robot, filt.scene, filt.config).step(Q0, u)
        if ref.path == "constructed" and ref.modified:
            return u
    raise AssertionError("no nominal makes the barrier active at Q0")


def _assert_fallback(filt: SafetyFilter, res, before: int, *words: str) -> None:
    assert res.path == "fallback", (res.path, res.reason)
    assert np.array_equal(res.u, np.zeros(filt.robot.n))
    assert np.all(np.isfinite(res.u))
    for w in words:
        assert w.lower() in res.reason.lower(), res.reason
    assert res.fallbacks == before + 1 == filt.fallbacks


def _assert_recovers(filt: SafetyFilter, u_nom: np.ndarray) -> None:
    before = filt.fallbacks
    res = filt.step(Q0, u_nom)
    assert res.path in ("constructed", "fast"), (res.path, res.reason)
    assert filt.fallbacks == before
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= filt.vmax)
    assert np.linalg.norm(res.u) > 0


def test_construction_failure_falls_back_and_recovers(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    real = BarrierBuilder.build

    def infeasible(self, *a, **k):
        return ConstructionResult(None, "PrimalInfeasible (forced)", 0.1, 3, 1, 0, 0)

    monkeypatch.setattr(BarrierBuilder, "build", infeasible)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "construction", "infeasible")
    res = filt.step(Q0, u)  # a second failing tick counts again
    _assert_fallback(filt, res, 1, "construction")
    monkeypatch.setattr(BarrierBuilder, "build", real)
    _assert_recovers(filt, u)


def _nan_batch(monkeypatch):
    real = DistanceModel.batch

    def nan_batch(self, Q, mask=None):
        out = real(self, Q, mask)
        out[::7] = np.nan
        return out

    monkeypatch.setattr(DistanceModel, "batch", nan_batch)


def test_nan_samples_fall_back_and_recover(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    _nan_batch(monkeypatch)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0)
    monkeypatch.undo()
    _assert_recovers(filt, u)


@pytest.mark.xfail(strict=True, reason=(
    "BUG construction.py BarrierBuilder.build: aligned_basis(Y, h_hat) runs before the "
    "try block and the finiteness check, so NaN samples raise LinAlgError out of build() "
    "(documented 'never raises'); the filter still falls back to zero (catch-all in "
    "SafetyFilter.step) but the reason is 'error: LinAlgError: SVD did not converge in "
    "Linear Least Squares' instead of 'construction: non-finite samples'"))
def test_nan_samples_reason_names_the_fault(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    _nan_batch(monkeypatch)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "construction", "non-finite")


def test_exception_inside_the_method_falls_back(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)

    def boom(self, *a, **k):
        raise RuntimeError("coal exploded")

    monkeypatch.setattr(DistanceModel, "batch", boom)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "RuntimeError", "coal exploded")
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_osqp_failure_hook(robot, near_scene):
    filt = _filter(robot, near_scene, method="linearized_sdf")
    u = _nominal(filt)
    qp = filt.method.qp
    qp.force_failure = True
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "qp", "OSQP", "forced")
    qp.force_failure = False
    _assert_recovers(filt, u)


def test_socp_failure_falls_back(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    monkeypatch.setattr(ExactBarrierQP, "solve",
                        lambda self, *a, **k: QPResult(None, "SOCP MaxIterations", 1.0))
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "qp", "SOCP", "MaxIterations")
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_socp_returning_nan_is_never_published(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    monkeypatch.setattr(ExactBarrierQP, "solve",
                        lambda self, *a, **k: QPResult(np.full(7, np.nan), "solved", 1.0))
    res = filt.step(Q0, u)
    assert res.path == "fallback" and np.array_equal(res.u, np.zeros(7))
    assert filt.fallbacks == 1
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_overrun_tick_still_returns_a_valid_command(robot, near_scene, monkeypatch):
    """A distance call that takes 3 periods. The core has no notion of a
    deadline: it returns the (valid, filtered) command and reports the time
    in ``times['total']``; detecting the overrun is the node's job (see the
    node part and the report of issue 7)."""
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    period_ms = filt.config.dt * 1e3
    real = DistanceModel.pair_distances

    def slow(self, q):
        time.sleep(3 * filt.config.dt)
        return real(self, q)

    monkeypatch.setattr(DistanceModel, "pair_distances", slow)
    res = filt.step(Q0, u)
    assert res.times["total"] > 3 * period_ms
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= filt.vmax)
    assert res.path in ("constructed", "fast", "fallback")
    monkeypatch.undo()
    res = filt.step(Q0, u)
    assert res.times["total"] < 3 * period_ms


def test_invalid_inputs_count_as_fallbacks_and_recover(robot, near_scene):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    cases = [(Q0, np.full(7, np.nan), "nominal"), (Q0, np.full(7, np.inf), "nominal"),
             (Q0, np.ones(6), "nominal"), (Q0, np.array([]), "nominal"),
             (np.full(7, np.nan), u, "joint positions"), (Q0[:3], u, "joint positions")]
    for k, (q, un, word) in enumerate(cases):
        res = filt.step(q, un)
        _assert_fallback(filt, res, k, word)
    res = filt.step(Q0, np.full(7, 1e308))  # finite but huge: clipped, not refused
    assert np.all(np.abs(res.u) <= filt.vmax) and np.all(np.isfinite(res.u))
    _assert_recovers(filt, u)
