"""The command's validity: the profile that ends at rest and its messages."""
import numpy as np
import pytest

from cbf_filter.core.command import ValidityProfile, hermite_sample
from cbf_filter.nodes.command_msgs import (command_expiry, trajectory_arrays,
                                           trajectory_command, velocity_command)
from cbf_filter.nodes.convert import InputError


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


def test_a_command_starts_at_publication_but_no_later_than_one_period_after_its_tick():
    from cbf_filter.core.command import command_start
    from cbf_filter.core.safety_filter import FilterConfig
    assert FilterConfig(command_validity=0.015).start_delay == pytest.approx(0.01)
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


@pytest.mark.parametrize('compute', [0.004, 0.008, 0.018])
def test_realtime_arm_executes_a_slow_ticks_whole_step(monkeypatch, compute):
    """The soak's arm: a command computed for ``compute`` s travels its whole
    step ``u·T`` when published within one period of its tick, and loses only
    what it was later than that (anchored at the tick's start, an 18 ms tick
    kept 0.2 ms of its 15 ms travel, and the arm could not retreat)."""
    from cbf_filter.core.safety_filter import FilterConfig
    from cbf_filter.tools import realtime_arm
    clock = [100.0]
    monkeypatch.setattr(realtime_arm.time, 'perf_counter', lambda: clock[0])
    cfg = FilterConfig(command_validity=0.015, tick_budget=0.6)
    arm = realtime_arm.RealTime(_Clear(), cfg, substeps=2, wall0=100.0)
    q0, u = np.zeros(2), np.array([1.0, -0.5])
    arm.tick_start, clock[0] = 100.0, 100.0 + compute
    q = arm.after_step(q0, u, _Still())
    arm.tick_start = clock[0] = 100.5  # nothing newer for long: the command came to rest
    q = arm.after_step(arm.before_step(q, 0.5), np.zeros(2), _Still())
    lost = max(compute - cfg.start_delay, 0.0)
    assert np.allclose(q - q0, u * (cfg.horizon - lost))

