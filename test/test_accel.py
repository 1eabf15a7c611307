"""The filter on an arm that cannot change its velocity at once: commands
within ``a·dt`` of the executed velocity on every path, the command's travel
(held, braked, sampled by a controller) within ``verified_travel``, the
braking fallback, and a lagging closed loop that collides when the filter
assumes instant velocity changes and does not when it is told the limits."""
import math
from dataclasses import replace

import numpy as np
import pytest

from cbf_filter.core.filter.command import ValidityProfile, hermite_sample, verified_travel
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.robot.limits import AccelerationLimits, lagged_velocity
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries

from test_filter import Q0, Q1, one_ball, robot  # noqa: F401 (fixtures)

DT, H = 0.01, 0.001  # the filter's period, the plant's step


def _lagging_loop(robot, scene, cfg, a, ticks=400, deadline_every=0):
    """The one_ball approach with a 1 kHz plant limited to ``a`` (rad/s²):
    the true clearance every plant step, and every command's distance from
    the velocity the arm executed when it was computed (over ``a·dt``)."""
    f = SafetyFilter(robot, scene, cfg)
    dm = DistanceModel(robot, obstacle_geometries(scene))
    acc = np.full(robot.n, a)
    q, v = Q0.copy(), np.zeros(robot.n)
    hmin, worst, paths = math.inf, 0.0, {}
    for k in range(ticks):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        late = deadline_every and k % deadline_every == 0
        r = f.step(q, u_nom, k * DT, v_arm=v, deadline=-math.inf if late else None)
        assert np.all(np.isfinite(r.u)) and np.all(np.abs(r.u) <= robot.velocity + 1e-12)
        worst = max(worst, float(np.max(np.abs(r.u - v) / (a * DT))))
        paths[r.path] = paths.get(r.path, 0) + 1
        for _ in range(round(DT / H)):
            v = lagged_velocity(v, r.u, acc, H)
            q = q + v * H
            hmin = min(hmin, dm.h(q))
    return hmin, worst, paths, q


def test_a_lagging_arm_collides_when_the_filter_assumes_instant_velocity_and_not_when_told(
        robot, one_ball):
    a = 2.0
    h_blind, worst_blind, _, _ = _lagging_loop(robot, one_ball, FilterConfig(), a)
    cfg = FilterConfig(acceleration=(a,))
    h_told, worst, paths, q = _lagging_loop(robot, one_ball, cfg, a)
    assert h_blind < 0.0 and worst_blind > 10.0  # today's commands: 10x the limit and more
    assert h_told >= cfg.margin * 0.9
    assert worst <= 1.0 + 1e-9  # never beyond a·dt of the executed velocity
    assert paths.get("constructed", 0) > 0  # the barrier acted, not only the fast path
    assert np.linalg.norm(q - Q0) > 0.3  # and the arm went on (not stopped at the start)


def test_every_path_stays_within_a_dt_deadline_answers_and_fallbacks_too(robot, one_ball):
    a = 5.0
    cfg = FilterConfig(acceleration=(a,), fallback="zero")
    hmin, worst, paths, _ = _lagging_loop(robot, one_ball, cfg, a, ticks=300, deadline_every=3)
    assert paths.get("deadline", 0) >= 90 and paths.get("constructed", 0) > 0
    assert worst <= 1.0 + 1e-9 and hmin >= 0.0
    # An invalid tick brakes from the executed velocity: within a·dt, same direction.
    f = SafetyFilter(robot, one_ball, cfg)
    v = np.array([0.4, -0.2, 0.0, 0.3, 0.0, 0.1, 0.0])
    r = f.step(Q0, np.full(robot.n, np.nan), 0.0, v_arm=v)
    assert r.path == "fallback" and "braking" in r.reason and "invalid nominal" in r.reason
    assert np.all(np.abs(r.u - v) <= a * DT + 1e-12) and np.any(r.u != 0.0)
    assert np.allclose(r.u / np.linalg.norm(r.u), v / np.linalg.norm(v))


def test_fallbacks_brake_along_the_direction_to_rest_within_the_braking_travel(robot, one_ball):
    """Successive fallbacks are the synchronised stop: at rest after τ, having
    moved ``v·τ/2`` (up to one period's step) along ``v``."""
    a = 2.0
    f = SafetyFilter(robot, one_ball, FilterConfig(acceleration=(a,)))
    v0 = np.array([0.4, -0.2, 0.0, 0.3, 0.0, 0.1, 0.0])
    tau = f.limits.braking_time(v0)
    v, travel, ticks = v0.copy(), np.zeros(robot.n), 0
    while np.any(v) and ticks < 1000:
        r = f.step(Q0, np.full(robot.n, np.inf), ticks * DT, v_arm=v)
        assert r.path == "fallback" and np.all(np.abs(r.u - v) <= a * DT + 1e-12)
        travel += r.u * DT
        v, ticks = r.u, ticks + 1
    assert ticks == math.ceil(tau / DT)
    assert np.allclose(travel / np.linalg.norm(travel), v0 / np.linalg.norm(v0))
    assert 0.5 * tau - DT <= np.linalg.norm(travel) / np.linalg.norm(v0) <= 0.5 * tau


def _run_to_the_limit(robot, cfg, a, j):
    """Joint ``j`` driven at full speed to its upper limit on the lagging
    arm: the highest position it reaches, and the worst command over the
    braking speed ``limit_speed`` (+ a·dt) at the tick's position."""
    f = SafetyFilter(robot, None, cfg)
    upper = robot.upper[j] - cfg.joint_limit_margin
    lim = AccelerationLimits(np.full(robot.n, a), np.full(robot.n, math.inf))
    q, v = Q0.copy(), np.zeros(robot.n)
    q[j] = upper - 0.6
    qmax, over = -math.inf, -math.inf
    for k in range(300):
        u_nom = np.zeros(robot.n)
        u_nom[j] = robot.velocity[j]
        r = f.step(q, u_nom, k * DT, v_arm=v)
        over = max(over, r.u[j] - lim.limit_speed(np.full(robot.n, upper - q[j]))[j] - a * DT)
        for _ in range(10):
            v = lagged_velocity(v, r.u, np.full(robot.n, a), H)
            q = q + v * H
            qmax = max(qmax, q[j])
    return qmax, over


def test_a_joint_moving_to_its_limit_brakes_in_time(robot):
    """With the limits the joint stops within its margin (up to the lag
    ``a·dt²/2``), never beyond the URDF limit; without them the lagging arm
    overshoots the limit."""
    a, j = 2.0, 1
    cfg = FilterConfig(acceleration=(a,), method="passthrough")
    qmax, over = _run_to_the_limit(robot, cfg, a, j)
    upper = robot.upper[j] - cfg.joint_limit_margin
    assert qmax <= upper + 0.5 * a * DT ** 2 and upper - qmax < 0.05 and over <= 1e-12
    blind, _ = _run_to_the_limit(robot, FilterConfig(method="passthrough"), a, j)
    assert blind > robot.upper[j]


def test_the_travel_formula_covers_the_profile_the_controller_hold_and_the_watchdog():
    lim = AccelerationLimits(np.array([2.0, 4.0]), np.full(2, math.inf))
    u, T, Pc, dt = np.array([0.5, -1.2]), 0.015, 0.01, 0.01
    tau = lim.braking_time(u)
    assert tau == pytest.approx(0.3)
    S = verified_travel(u, T, lim, Pc)
    assert S == pytest.approx(T + tau / 2 + Pc)
    p = ValidityProfile(T, dt, tau)
    assert p.ramp == tau and p.hold == pytest.approx(T) and p.total == pytest.approx(T + tau / 2)
    assert float(p.travel(p.validity)) == pytest.approx(p.total)
    times, pos, vel = p.knots(np.zeros(2), u)
    decel = np.abs(np.diff(vel, axis=0)) / np.diff(times)[:, None]
    assert np.all(decel <= lim.acceleration + 1e-9)  # the way to rest is within the limits
    # A controller sampling the profile every Pc (any phase) and holding each sample.
    worst = 0.0
    for phase in np.linspace(0.0, Pc, 21, endpoint=False):
        ts = np.arange(-phase, p.validity + Pc, Pc)
        held = [hermite_sample(times, pos, vel, max(t, 0.0))[1] if t >= 0 else np.zeros(2)
                for t in ts]
        worst = max(worst, float(np.max(np.sum(held, axis=0) * Pc / u)))
    assert p.total < worst <= S + 1e-12  # the hold travels more than the profile, within S
    # The velocity route: full speed to the expiry T, then the watchdog's steps at 1 kHz.
    steps, vw, travel = 0.001, u.copy(), u * T
    while np.any(vw):
        vw = lim.brake_step(vw, steps)
        travel = travel + vw * steps
    assert np.all(travel / u <= verified_travel(u, T, lim) + 1e-12)
    # Without limits and controller: T, and the profile of before (bit for bit).
    assert verified_travel(u, T, AccelerationLimits.none(2)) == T == verified_travel(u, T)
    old = ValidityProfile(T, dt)
    assert (old.hold, old.validity) == (T - 0.5 * dt, T + 0.5 * dt)


def test_without_limits_every_tick_is_as_before(robot, one_ball):
    """``acceleration = (inf,)`` (no joint limited) and a measured velocity
    change nothing: the same commands bit for bit, the same profiles."""
    base = SafetyFilter(robot, one_ball, FilterConfig())
    same = SafetyFilter(robot, one_ball, FilterConfig(acceleration=(math.inf,)))
    assert not same.limits.limited and not same.accounts_stop
    q = Q0.copy()
    for k in range(150):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        a = base.step(q, u_nom, k * DT)
        b = same.step(q, u_nom, k * DT, v_arm=np.full(robot.n, 9.0))
        assert np.array_equal(a.u, b.u) and a.path == b.path and b.travel == b.horizon
        q = q + a.u * DT
    u = np.array([0.3, -0.1, 0.2, 0.0, 0.5, 0.0, -0.2])
    for x, y in zip(same.validity_profile(u).knots(q, u),
                    ValidityProfile(same.command_horizon, DT).knots(q, u)):
        assert np.array_equal(x, y)


def test_the_tick_verifies_the_whole_stop_and_the_controller_hold(robot, one_ball):
    a = 2.0
    f = SafetyFilter(robot, one_ball, FilterConfig(acceleration=(a,), controller_rate_hz=100.0))
    v = np.full(robot.n, 0.2)
    r = f.step(Q0, v, 0.0, v_arm=v)
    corner = np.minimum(np.abs(v) + a * DT, robot.velocity)
    assert r.travel == pytest.approx(f.horizon + 0.5 * float(np.max(corner / a)) + 0.01)
    assert r.travel >= verified_travel(r.u, f.horizon, f.limits, 0.01)
    prof = f.validity_profile(r.u)
    assert prof.braking == pytest.approx(f.limits.braking_time(r.u))
    assert prof.total + 0.01 <= r.travel + 1e-12


@pytest.mark.parametrize("bad,match", [
    (dict(acceleration=(1.0, 2.0)), "^acceleration: need 1 value or 7"),
    (dict(acceleration=(1.0,), jerk=(1.0, 2.0, 3.0)), "^jerk: need 1 value or 7"),
    (dict(acceleration=(0.0,)), "^acceleration: must be"),
    (dict(jerk=(10.0,)), "^jerk: needs acceleration"),
    (dict(controller_rate_hz=-1.0), "^controller_rate_hz: must be"),
])
def test_bad_limits_are_refused_naming_the_field(robot, bad, match):
    with pytest.raises(ValueError, match=match):
        SafetyFilter(robot, None, FilterConfig(**bad))


def test_the_state_prediction_follows_the_lagging_arm_from_its_measured_velocity(robot):
    """A state ``age`` old with velocity ``v`` measured, the arm commanded
    ``u``: the filter starts from where the lagging plant is then (the 1 kHz
    plant integrated), and centres the rate box on its velocity then."""
    a, age = 2.0, 0.02
    f = SafetyFilter(robot, None, FilterConfig(acceleration=(a,), method="passthrough"))
    u = np.array([0.3, -0.2, 0.0, 0.1, 0.0, 0.0, 0.05])
    f.record_command(u)
    v = np.array([0.0, 0.0, 0.1, 0.1, -0.1, 0.0, 0.05])
    q, vp = Q0.copy(), v.copy()
    for _ in range(round(age / 1e-5)):  # the plant, finely
        vp = lagged_velocity(vp, u, np.full(robot.n, a), 1e-5)
        q = q + vp * 1e-5
    assert np.allclose(f.predict(Q0, 0.0, age, v), q, atol=1e-6)
    assert np.allclose(f.predict(Q0, 0.0, age), Q0 + u * age)  # not measured: the command's
    r = f.step(Q0, np.full(robot.n, 5.0), 0.0, q_age=age, v_arm=v)
    assert np.allclose(r.u, np.minimum(vp + a * DT, robot.velocity), atol=1e-6)


def _jerk_loop(robot, scene, cfg, a, ticks=300):
    """The one_ball approach on a plant limited to ``a``: the commands, the
    executed velocities they started from, the paths, the least true clearance."""
    f = SafetyFilter(robot, scene, cfg)
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q, v, us, vs, paths, hmin = Q0.copy(), np.zeros(robot.n), [], [], [], math.inf
    for k in range(ticks):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        vs.append(v)
        r = f.step(q, u_nom, k * DT, v_arm=v)
        us.append(r.u)
        paths.append(r.path)
        for _ in range(round(DT / H)):
            v = lagged_velocity(v, r.u, np.full(robot.n, a), H)
            q = q + v * H
            hmin = min(hmin, dm.h(q))
    return np.array(us), np.array(vs), np.array(paths), hmin


def test_jerk_limits_bound_the_methods_commands_and_never_the_braking(robot, one_ball):
    """A jerk limit narrows the method's box to ``2·u_last − u_before ± j·dt²``
    (here 0.01 rad/s against the rate box's 0.05): no collision; every
    command the method answers is within ``j`` per joint (or on the rate
    box's edge, where the box holds no such command); only the braking
    fallback, which the guarantee needs at the full ``a``, may exceed it."""
    a, j = 5.0, 100.0
    cfg = FilterConfig(acceleration=(a,), lag_fraction=0.0)  # the whole rate box, a·dt
    free, _, _, _ = _jerk_loop(robot, one_ball, cfg, a)
    us, vs, paths, hmin = _jerk_loop(robot, one_ball, replace(cfg, jerk=(j,)), a)
    assert hmin >= 0.0
    jerk = lambda u: np.abs(u[2:] - 2.0 * u[1:-1] + u[:-2]) / DT ** 2  # noqa: E731
    assert np.max(jerk(free)) > 5.0 * j  # what the limit has to stop
    method = np.isin(paths[2:], ("fast", "constructed"))
    within = jerk(us) <= j * (1.0 + 1e-6)
    edge = np.abs(us[2:] - vs[2:]) >= a * DT - 1e-9
    assert np.all((within | edge)[method])
    assert np.mean(np.all(within, axis=1)[method]) > 0.95 and method.mean() > 0.6
    assert np.all(paths[2:][~np.all(within, axis=1)] != "deadline")
    assert np.linalg.norm(np.sum(us, axis=0) * DT) > 0.3  # and the arm went on


def test_the_lag_counts_what_was_sent_not_what_a_late_tick_computed(robot, one_ball):
    """A late tick sends the held command, not the one it computed: two filters
    that computed different commands on that tick but sent the same one carry
    the same state into the next tick and answer it alike (what makes a replay
    exact after a late tick, where the node computed against its clock)."""
    cfg = FilterConfig(acceleration=(2.0,))
    node, replay = SafetyFilter(robot, one_ball, cfg), SafetyFilter(robot, one_ball, cfg)
    zero = np.zeros(robot.n)
    u_nom = np.clip(2.0 * (Q1 - Q0), -robot.velocity, robot.velocity)
    for f in (node, replay):
        f.record_command(zero)
    a = node.step(Q0, u_nom, 0.0, v_arm=zero)
    b = replay.step(Q0, 0.01 * u_nom, 0.0, v_arm=zero)  # computed otherwise (no clock)
    assert not np.allclose(a.u, b.u)
    for f in (node, replay):  # both send the held command: zero, equal to the one before
        f.record_command(zero)
    assert np.array_equal(node.track.w_prev, replay.track.w_prev)
    assert np.array_equal(node.track.w_prev, zero)
    x, y = node.step(Q0, u_nom, DT, v_arm=zero), replay.step(Q0, u_nom, DT, v_arm=zero)
    assert np.array_equal(x.u, y.u) and x.path == y.path
    # A replay's seeding repeat of the command sent before changes nothing.
    w = x.u.copy()
    node.record_command(w)
    before = node.track.w_prev.copy()
    node.record_command(w, repeat=True)
    assert np.array_equal(node.track.w_prev, before)
