"""A tick out of time: the deadline command, in the core (no ROS).

The deadline command is the nominal scaled until the Lipschitz bound proves
its whole step clear over the horizon; these tests check that claim against
exact distances, that a tick cut short mid-construction answers exactly what
a replay (``deadline=-inf``) answers, and that closing the loop on deadline
commands alone never goes below the margin.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.methods.sampled_cbf import SampledCBF
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries
from cbf_filter.core.obstacles.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent


ROBOT = Robot.from_file(ROOT / "urdf" / "gen3.urdf")  # (module-level: every test uses both)
WINDOW = load_scene(ROOT / "config" / "scenes" / "window.yaml")
robot, window = (pytest.fixture(scope="module", name=n)(lambda v=v: v)
                 for n, v in (("robot", ROBOT), ("window", WINDOW)))


@pytest.mark.parametrize("method", ["sampled_cbf", "linearized_sdf"])
def test_deadline_command_keeps_the_whole_step_clear(robot, window, method):
    """sampled_cbf certifies a linearised step when the scaled nominal is
    slower than the nominal; other methods answer with the scaled nominal."""
    cfg = FilterConfig(command_validity=0.03, method=method)
    f = SafetyFilter(robot, window, cfg)
    truth = DistanceModel(robot, obstacle_geometries(window))
    rng = np.random.default_rng(3)
    q0 = np.array(window.start, float)
    scaled = linear = 0
    for _ in range(40):
        q = q0 + rng.normal(0, 0.08, robot.n)
        u_nom = rng.normal(0, 0.6, robot.n)
        r = f.step(q, u_nom, 0.0, deadline=-math.inf)
        assert r.path == "deadline" and "out of time" in r.reason
        assert np.all(np.abs(r.u) <= f.vmax + 1e-12)
        if r.h < cfg.margin:
            assert not np.any(r.u)  # inside the margin: zero
            continue
        h_step = [truth.h(q + r.u * cfg.horizon * a) for a in np.linspace(0, 1, 11)]
        if "linearised step" in r.reason:
            # certified like a constructed step: the end point keeps 0.9 x margin (or
            # no less than now), no point of the step is in contact
            linear += 1
            assert h_step[-1] >= min(r.h, 0.9 * cfg.margin) - 1e-9, (h_step, r.reason)
            assert min(h_step) >= 0.0, (h_step, r.reason)
            continue
        # u is a multiple of the clipped nominal, no larger, clear by the bound
        base = np.clip(u_nom, -f.vmax, f.vmax)
        s = float(r.u @ base / (base @ base))
        assert 0.0 <= s <= 1.0 + 1e-12 and np.allclose(r.u, s * base, atol=1e-12)
        scaled += s < 1.0
        assert min(h_step) >= cfg.margin - 1e-9, (h_step, r.reason)
    # the answer of each method was exercised, not only clear balls
    assert (linear > 0) if method == "sampled_cbf" else (scaled > 0 and linear == 0)
    assert f.deadlines == 40


def _constructed_states(robot, scene, count=8):
    """(q, u_nom, t) of ticks that build a barrier: a closed loop to the goal."""
    f = SafetyFilter(robot, scene, FilterConfig(command_validity=0.03))
    q = np.array(scene.start, float)
    goal = np.array(scene.waypoints[-1], float)
    out = []
    for k in range(400):
        u_nom = np.clip(2.0 * (goal - q), -0.5 * f.vmax, 0.5 * f.vmax)
        r = f.step(q, u_nom, 0.01 * k)
        if r.path == "constructed":
            out.append((q.copy(), u_nom, 0.01 * k))
            if len(out) == count:
                break
        q = q + r.u * 0.01
    assert out, "the loop never built a barrier"
    return out


def test_a_tick_cut_short_answers_what_a_replay_answers(robot, window, monkeypatch):
    """The live tick runs out of time inside the construction (as if the
    first barrier had taken the rest of the budget); the replay takes the
    deadline command at once: the same command, bit for bit."""
    states = _constructed_states(robot, window)
    cfg = FilterConfig(command_validity=0.03)  # no wall-clock budget: only the patch decides
    target = SampledCBF._target

    def slow_target(self, x, *args):
        x.deadline = -math.inf  # the construction starts, then time runs out
        return target(self, x, *args)

    monkeypatch.setattr(SampledCBF, "_target", slow_target)
    live, replay = SafetyFilter(robot, window, cfg), SafetyFilter(robot, window, cfg)
    for q, u_nom, t in states:
        a = live.step(q, u_nom, t)
        b = replay.step(q, u_nom, t, deadline=-math.inf)
        assert a.path == b.path == "deadline" and np.array_equal(a.u, b.u)


def test_no_deadline_without_a_budget(robot, window):
    f = SafetyFilter(robot, window, FilterConfig())
    r = f.step(np.array(window.start, float), np.full(robot.n, 0.3), 0.0)
    assert r.path != "deadline" and f.deadlines == 0


@pytest.mark.parametrize("field,value", [("command_validity", 0.001), ("tick_budget", 1.5),
                                         ("command_validity", -1.0)])
def test_validity_and_budget_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        FilterConfig(**{field: value}).validate()


def test_horizon_is_the_validity(robot, window):
    f = SafetyFilter(robot, window, FilterConfig(command_validity=0.03))
    assert f.horizon == pytest.approx(0.03)
    r = f.step(np.array(window.start, float), np.zeros(robot.n), 0.0)
    assert r.horizon == pytest.approx(0.03)


def test_closed_loop_on_deadline_commands_alone_never_enters_the_margin(robot, window):
    """Every tick out of time: the arm moves only as far as the bound allows
    and creeps to the margin, never past it (exact clearance along each step)."""
    cfg = FilterConfig(command_validity=0.03)
    f = SafetyFilter(robot, window, cfg)
    truth = DistanceModel(robot, obstacle_geometries(window))
    q = np.array(window.start, float)
    goal = np.array(window.waypoints[-1], float) if window.waypoints else q + 0.5
    hmin = math.inf
    for k in range(150):
        u_nom = np.clip(2.0 * (goal - q), -f.vmax, f.vmax)
        r = f.step(q, u_nom, 0.01 * k, deadline=-math.inf)
        for a in (0.25, 0.5, 0.75, 1.0):
            hmin = min(hmin, truth.h(q + r.u * cfg.dt * a))
        q = q + r.u * cfg.dt
    assert hmin >= cfg.margin - 1e-9
