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
