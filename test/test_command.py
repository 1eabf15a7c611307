"""The command's validity: the profile that ends at rest and its messages."""
import math

import numpy as np
import pytest

from cbf_filter.core.filter.command import ValidityProfile, hermite_sample
from cbf_filter.nodes.command_msgs import (command_expiry, trajectory_arrays,
                                           trajectory_command, velocity_command)
from cbf_filter.nodes.inputs import InputError


@pytest.mark.parametrize('horizon,period', [(0.03, 0.01), (0.015, 0.01), (0.01, 0.01)])
def test_profile_interpolates_exactly_and_stays_on_the_verified_step(horizon, period):
    p = ValidityProfile(horizon, period)
    q, u = np.array([0.1, -0.2]), np.array([1.0, -2.0])
    t, P, V = p.knots(q, u)
    assert t[-1] == pytest.approx(horizon + period / 2) and np.all(V[-1] == 0)
    assert p.travel(t[-1]) == pytest.approx(horizon)  # the whole travel is u·T
    for s in np.linspace(0.0, p.validity + 0.01, 57):
        pos, vel = hermite_sample(t, P, V, float(s))
        assert np.allclose(pos, q + u * p.travel(s)), s
        assert np.allclose(vel, u * p.speed(s) * (s < p.validity)), s
        assert 0.0 <= p.travel(s) <= horizon + 1e-15  # on the step q + u·[0, T]


def test_on_time_ticks_execute_only_the_constant_part():
    p = ValidityProfile(0.015, 0.01)  # the node's default: 1.5 periods
    assert p.hold == pytest.approx(0.01) and p.speed(0.0099) == 1.0


def test_profile_refuses_validity_shorter_than_period():
    with pytest.raises(ValueError, match='period <= horizon'):
        ValidityProfile(0.005, 0.01)


def test_velocity_command_carries_its_expiry():
    msg = velocity_command([0.5, -1.0], 7_000_000_042)
    assert list(msg.data) == [0.5, -1.0] and command_expiry(msg) == 7_000_000_042
    assert command_expiry(velocity_command([0.5], None)) is None


def test_trajectory_round_trip_by_joint_name():
    p = ValidityProfile(0.03, 0.01)
    msg = trajectory_command(['a', 'b'], np.zeros(2), np.array([1.0, 2.0]), 5_000_000_001, p)
    start, t, P, V = trajectory_arrays(msg, ['b', 'a'])
    assert start == 5_000_000_001 and np.allclose(V[0], [2.0, 1.0]) and np.allclose(t, p.times())


def test_trajectory_errors_name_the_field():
    p = ValidityProfile(0.03, 0.01)
    msg = trajectory_command(['a', 'b'], np.zeros(2), np.ones(2), 0, p)
    with pytest.raises(InputError, match="lacks 'c'"):
        trajectory_arrays(msg, ['a', 'c'])
    msg.points[1].velocities = [1.0]
    with pytest.raises(InputError, match=r'points\[1\].velocities has 1'):
        trajectory_arrays(msg, ['a', 'b'])
    msg.points[1].velocities = [float('nan'), 1.0]
    with pytest.raises(InputError, match='NaN'):
        trajectory_arrays(msg, ['a', 'b'])


def test_a_velocity_command_starts_at_publication_but_no_later_than_d_after_its_tick():
    from cbf_filter.core.filter.command import command_start
    from cbf_filter.core.filter.safety_filter import FilterConfig
    assert FilterConfig(command_validity=0.015).start_delay == pytest.approx(0.02)  # 2 periods
    assert FilterConfig().start_delay == 0.0  # no validity: one period from the tick, in sim
    assert command_start(1_000, 1_004, 10) == 1_004  # on time: from publication
    assert command_start(1_000, 1_018, 10) == 1_010  # later than D: D after the tick


class _Clear:
    """A truth model with one far pair (only the arm's travel matters here)."""
    pairs = [('a', 'b')]

    def pair_distances(self, q):
        return np.array([1.0])


class _Still:
    moving = False


@pytest.mark.parametrize('compute', [0.004, 0.008, 0.018, 0.025])
def test_realtime_arm_executes_a_slow_ticks_whole_step_or_nothing(monkeypatch, compute):
    """The soak's arm: a command is stamped its tick's start + D; computed
    within D it travels its whole step ``u·T`` from there, while the command
    before runs until that stamp; published after its stamp it is sent as
    zero (the node's ``late``) and the arm only finishes the command before."""
    from cbf_filter.core.filter.safety_filter import FilterConfig
    from cbf_filter.tools import realtime_arm
    clock = [100.0]
    monkeypatch.setattr(realtime_arm.time, 'perf_counter', lambda: clock[0])
    cfg = FilterConfig(command_validity=0.015, tick_budget=0.6)
    arm = realtime_arm.RealTime(_Clear(), cfg, substeps=2, wall0=100.0)
    q0, u = np.zeros(2), np.array([1.0, -0.5])
    arm.tick_start, clock[0] = 100.0, 100.0 + compute
    sent = arm.send(u)
    q = arm.after_step(q0, sent, _Still())
    assert np.allclose(q, q0)  # nothing runs before the stamp 100.0 + D
    arm.tick_start = clock[0] = 100.5  # nothing newer for long: the command came to rest
    q = arm.before_step(q, 0.5)
    late = compute > cfg.start_delay
    assert np.allclose(q - q0, 0.0 if late else u * cfg.horizon)
    assert arm.report()['zeroed_late'] == int(late)


def test_realtime_arm_counts_a_tick_late_only_past_a_whole_period(monkeypatch):
    """The soak's ``late_ticks``: a tick that starts more than one period after
    it was due is late (and starts now, not skipped); one that starts early
    sleeps to its due time, one a little behind starts at once, neither late."""
    from cbf_filter.core.filter.safety_filter import FilterConfig
    from cbf_filter.tools import realtime_arm
    clock, slept = [100.0], []

    def sleep(s: float) -> None:  # the fake clock moves by what is slept
        slept.append(s)
        clock[0] += s

    monkeypatch.setattr(realtime_arm.time, 'perf_counter', lambda: clock[0])
    monkeypatch.setattr(realtime_arm.time, 'sleep', sleep)
    cfg = FilterConfig(command_validity=0.015)
    arm = realtime_arm.RealTime(_Clear(), cfg, substeps=2, wall0=100.0)
    dt = cfg.dt
    clock[0] = 100.0 + 2 * dt - 0.004  # tick 2 asked for early: it waits for its due time
    assert arm.wait(2) == pytest.approx(2 * dt) and slept == [pytest.approx(0.004)]
    clock[0] = 100.0 + 3 * dt + 0.5 * dt  # half a period behind: not late
    assert arm.wait(3) == pytest.approx(3.5 * dt) and arm.report()['late_ticks'] == 0
    clock[0] = 100.0 + 4 * dt + 1.5 * dt  # more than a period behind: late, starts now
    assert arm.wait(4) == pytest.approx(5.5 * dt) and arm.report()['late_ticks'] == 1
    assert len(slept) == 1


def _executed(segments, profile, a, b, steps=2000):
    """What an arm that runs each trajectory from its stamp until the next
    one's moves over [a, b], by fine integration (independent of the plan's
    closed form)."""
    ts = np.linspace(a, b, steps + 1)
    mid = 0.5 * (ts[1:] + ts[:-1])
    out = np.zeros(len(segments[0][1]))
    for t, dt in zip(mid, np.diff(ts)):
        live = [(s, u) for s, u in segments if s <= t]
        if live:
            s, u = live[-1]
            out += u * float(profile.speed(t - s)) * dt
    return out


def test_the_plan_predicts_what_the_sent_trajectories_move_the_arm_by():
    """q̂(S) = q(τ) + ∫ v: the plan's closed form equals the motion of an arm
    that runs each trajectory from its stamp, for a measurement older than
    the last command's start, between ticks, and after a gap in which the
    last command came to rest."""
    from cbf_filter.core.filter.command import CommandPlan, ValidityProfile
    prof = ValidityProfile(0.015, 0.01)
    plan = CommandPlan(prof)
    rng = np.random.default_rng(3)
    segs = []
    for k in range(6):
        s, u = 0.02 + 0.01 * k, rng.uniform(-1, 1, 3)
        plan.push(s, u)
        segs.append((s, u))
    q = rng.uniform(-1, 1, 3)
    for tau, at in ((0.043, 0.09), (0.061, 0.075), (0.02, 0.2), (0.05, 0.05)):
        want = q + _executed(segs, prof, tau, at)
        assert np.allclose(plan.predict(q, tau, at), want, atol=1e-4), (tau, at)  # (the sum)


def test_one_bad_prediction_is_not_carried_into_the_next():
    """The prediction is the measurement plus the plan's motion: an error in
    one measurement moves that tick's prediction only (a prediction fed back
    into the next one oscillated and grew without bound in a loaded demo)."""
    from cbf_filter.core.filter.command import CommandPlan, ValidityProfile
    plan = CommandPlan(ValidityProfile(0.015, 0.01))
    for k in range(4):
        plan.push(0.01 * k, np.array([0.5]))
    good = plan.predict(np.array([1.0]), 0.03, 0.05)
    bad = plan.predict(np.array([1.1]), 0.03, 0.05)  # a disturbed measurement
    plan.push(0.04, np.array([0.5]))
    after = plan.predict(np.array([1.0]), 0.04, 0.06)
    assert bad - good == pytest.approx(0.1)
    assert bad - good == pytest.approx(0.1)  # (predict changes nothing in the plan)
    segs = [(0.01 * k, np.array([0.5])) for k in range(5)]
    want = 1.0 + _executed(segs, plan.profile, 0.04, 0.06)  # as if the bad one never was
    assert after == pytest.approx(want, abs=1e-5)


def test_the_filter_predicts_from_its_plan_only_on_the_trajectory_route():
    """record_command with the tick time (a trajectory stamped t + D): the state is
    predicted over [t − q_age, t + D] from the plan; without it (velocity
    route), over q_age with the last command."""
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
    robot = Robot.from_file(default_urdf())
    q, u = robot.clamp_positions(np.zeros(robot.n)), np.full(robot.n, 0.1)
    velocity = SafetyFilter(robot, None, FilterConfig(command_validity=0.015))
    velocity.record_command(u)
    assert np.allclose(velocity.predict(q, 1.0, 0.005), q + u * 0.005)
    traj = SafetyFilter(robot, None, FilterConfig(command_validity=0.015))
    for k in range(3):
        traj.record_command(u, 0.97 + 0.01 * k)  # stamped t + D = 0.99, 1.00, 1.01
    # From the stamp (0.995) to the next start (1.02): 25 ms of u (each held 10 ms).
    assert np.allclose(traj.predict(q, 1.0, 0.005), q + u * 0.025)
    assert np.allclose(traj.predict(q, 1.0, math.nan), q)  # no age: as measured


def test_trajectories_ramp_in_so_the_controller_input_is_continuous_at_any_tick_phase():
    """With acceleration limits each trajectory starts at the plan's velocity
    at its stamp and ramps to its command at the limits: the plan sampled at
    1 kHz (any controller phase) changes by at most ``a·h`` per step, even
    with jittered ticks whose commands step by ``a·dt`` each, and the
    trajectory message (its knots, Hermite-interpolated) travels exactly the
    plan's ramp."""
    from cbf_filter.core.filter.command import CommandPlan, ramp_knots
    a, dt, h = 5.0, 0.01, 0.001
    prof = ValidityProfile(0.015, dt)
    plan, rng = CommandPlan(prof, depth=64), np.random.default_rng(3)
    u, starts = np.zeros(2), []
    for k in range(40):
        s = k * dt + rng.uniform(-0.004, 0.004)  # jittered starts, still in order
        u = u + rng.uniform(-a * dt, a * dt, 2)
        v0 = plan.velocity(s)
        ramp = float(np.max(np.abs(u - v0)) / a) if len(plan) else 0.0
        tau = float(np.max(np.abs(u)) / a)  # its stop at the limits
        hold = ValidityProfile(0.015, dt, tau).hold
        plan.push(s, u, tau, min(ramp, hold))
        starts.append(s)
    ts = np.arange(starts[1], starts[-1], h)
    V = np.array([plan.velocity(t) for t in ts])
    assert np.max(np.abs(np.diff(V, axis=0))) <= a * h * (1 + 1e-6) + 1e-12
    # travel = the integral of the velocity (trapezoid on a fine grid)
    fine = np.arange(starts[5], starts[9], 1e-5)
    Vf = np.array([plan.velocity(t) for t in fine])
    num = np.sum(0.5 * (Vf[1:] + Vf[:-1]) * 1e-5, axis=0)
    assert np.allclose(plan.travel(fine[0], fine[-1]), num, atol=1e-7)
    # the newest command's knots: Hermite gives the plan's velocity and travel
    v0, t_r = plan.last_ramp()
    last = ValidityProfile(0.015, dt, tau)
    times, P, Vk = ramp_knots(*last.knots(np.zeros(2), u), v0, u, t_r)
    for x in (0.0, 0.3 * t_r, t_r, 0.012, last.validity):
        p, v = hermite_sample(times, P, Vk, x)
        assert np.allclose(v, plan.velocity(starts[-1] + x), atol=1e-9)
        assert np.allclose(p, plan.travel(starts[-1], starts[-1] + x), atol=1e-9)
