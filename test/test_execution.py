"""core/filter/execution.py: the arm's trajectory travel and its past-expiry accounting."""
import numpy as np
import pytest

from cbf_filter.core.filter.command import ValidityProfile
from cbf_filter.core.filter.execution import NS, ActiveTrajectory, ExecutionCounts, seconds_past

Q = np.array([0.3, -1.0, 2.0])
U = np.array([1.0, -0.5, 0.25])
T0 = 1_700_000_000 * NS  # an absolute start, as a ROS clock gives it


def _profile_trajectory(validity=0.03, period=0.01, positions=True, joined=T0,
                        v_joined=None) -> tuple[ValidityProfile, ActiveTrajectory]:
    p = ValidityProfile(validity, period)
    t, P, V = p.knots(Q, U)
    return p, ActiveTrajectory(T0, t, P if positions else None, V, joined,
                               np.zeros(3) if v_joined is None else v_joined)


def _steps(traj, a_ns, b_ns, k):
    """Sum of the displacements over ``k`` equal steps from a to b."""
    edges = np.linspace(a_ns, b_ns, k + 1).astype(np.int64)
    return sum(traj.displacement(int(x), int(y)) for x, y in zip(edges[:-1], edges[1:]))


@pytest.mark.parametrize('positions', [True, False])
def test_travel_is_the_profiles_travel_whatever_the_steps(positions):
    p, traj = _profile_trajectory(positions=positions)
    whole = U * p.travel(p.validity)
    for k in (1, 3, 7, 100):  # steps that end after the trajectory: it holds, at rest
        assert np.allclose(_steps(traj, T0, T0 + NS // 10, k), whole, atol=1e-12), k
    # part way: the travel up to s
    for s in (0.005, 0.02, 0.025):
        got = traj.displacement(T0, T0 + int(s * NS))
        assert np.allclose(got, U * p.travel(s), atol=1e-12), (s, got)


def test_nothing_moves_after_the_end_and_the_end_time_is_the_validity():
    p, traj = _profile_trajectory()
    assert traj.end_ns == T0 + int(p.validity * NS)
    assert not np.any(traj.displacement(traj.end_ns, traj.end_ns + NS))
    counts = ExecutionCounts()
    flags = counts.trajectory_segment(traj, traj.end_ns - NS // 100, traj.end_ns + NS // 100)
    assert flags == set() and counts.trajectory_seconds_past_end == 0.0


def test_a_late_join_skips_what_was_due_before_it():
    """Joined 12 ms after the stamp (a late trajectory): it travels only what
    is left from there, and still ends at the same absolute time."""
    p, traj = _profile_trajectory(joined=T0 + 12 * NS // 1000)
    got = traj.displacement(T0, T0 + NS)
    assert np.allclose(got, U * (p.travel(p.validity) - p.travel(0.012)), atol=1e-12)


def test_lead_in_before_the_first_point_is_linear_in_velocity():
    """Joined 20 ms before the first point (a start in the future), moving at
    v_a: the velocity goes linearly to the first point's, travel (v_a + u)/2 · 20 ms."""
    v_a = np.array([0.2, 0.2, 0.2])
    p, ahead = _profile_trajectory(joined=T0 - 20 * NS // 1000, v_joined=v_a)
    lead = ahead.displacement(T0 - 20 * NS // 1000, T0)
    assert np.allclose(lead, 0.5 * (v_a + U) * 0.02, atol=1e-12)
    assert np.allclose(_steps(ahead, T0 - NS // 50, T0 + NS // 10, 13),
                       lead + U * p.travel(p.validity), atol=1e-12)


def test_velocity_only_points_integrate_linear_velocity_exactly():
    t = np.array([0.0, 0.1, 0.3])
    V = np.array([[1.0], [3.0], [0.0]])
    traj = ActiveTrajectory(T0, t, None, V, T0, np.zeros(1))
    # ∫ of 1 -> 3 over 0.1 s, then 3 -> 0 over 0.2 s
    assert traj.displacement(T0, T0 + NS)[0] == pytest.approx(0.2 + 0.3)
    assert traj.displacement(T0, T0 + NS // 20)[0] == pytest.approx(0.05 + 0.5 * 20 * 0.05 ** 2)


def test_seconds_past_and_velocity_accounting():
    assert seconds_past(0, 10 * NS, None) == 0.0
    assert seconds_past(0, 10 * NS, 4 * NS) == 6.0
    assert seconds_past(5 * NS, 10 * NS, 4 * NS) == 5.0
    assert seconds_past(0, 3 * NS, 4 * NS) == 0.0
    c = ExecutionCounts()
    c.new_velocity_command()
    ms = NS // 1000
    for k in range(10):  # 10 ms steps to 100 ms, expiry at 45 ms: 5 ms + 5 x 10 ms past it
        a, b = k * 10 * ms, (k + 1) * 10 * ms
        c.end_step(0.01, c.velocity_segment(a, b, True, 45 * ms))
    assert c.velocity_steps_past_expiry == 6
    assert c.velocity_seconds_past_expiry == pytest.approx(0.055)
    assert c.velocity_longest_past_expiry == pytest.approx(0.055)
    # a zero command is not "executed past its expiry"; one without an expiry is counted apart
    c.new_velocity_command()
    c.end_step(0.01, c.velocity_segment(200 * ms, 210 * ms, False, 45 * ms))
    c.end_step(0.01, c.velocity_segment(210 * ms, 220 * ms, True, None))
    assert c.velocity_steps_past_expiry == 6 and c.velocity_steps_without_expiry == 1
    assert c.steps == 12 and c.seconds == pytest.approx(0.12)
    assert dict(zip(c.labels(), c.values()))['velocity_commands'] == 2.0
    assert 'past their expiry 6 steps (0.055 s' in c.summary()


def test_no_motion_from_the_end_on_even_when_time_from_start_rounds_up():
    """time_from_start 0.3 s read as sec + nanosec·1e-9 is 0.30000000000000004:
    the end is the first nanosecond from which nothing moves."""
    t = np.array([0.0, 0.2, 0.1 * 3])  # 0.30000000000000004
    p = ValidityProfile(0.3, 0.1)
    _, P, V = p.knots(Q, U)
    traj = ActiveTrajectory(T0 + 123_456_789, t, P, V, T0, np.zeros(3))
    c = ExecutionCounts()
    for a in range(traj.end_ns - 20_000_000, traj.end_ns + 50_000_000, 3_333_333):
        assert c.trajectory_segment(traj, a, a + 10_000_000) == set(), a - traj.end_ns
    assert not np.any(traj.displacement(traj.end_ns, traj.end_ns + NS))


def test_every_execution_field_is_documented():
    from pathlib import Path
    text = (Path(__file__).resolve().parent.parent / 'docs' / 'ros-interface.md').read_text()
    missing = [f for f in ExecutionCounts.labels() if f'| `{f}` |' not in text]
    assert not missing, f'docs/ros-interface.md (mock_arm, ~/execution) lacks {missing}'


def test_a_trajectory_stamped_ahead_waits_and_a_newer_command_replaces_the_queued_ones():
    """mock_arm's queue: commands take over in the order of their takeover
    times; one queued later replaces every one that would take over at or
    after it (a zero stamped now drops a trajectory stamped ahead)."""
    import collections

    from cbf_filter.core.filter.execution import queue_command
    pending = collections.deque()
    queue_command(pending, 120, 'k')      # stamped ahead: waits for 120
    queue_command(pending, 130, 'k+1')    # the next tick's, later still
    assert list(pending) == [(120, 'k'), (130, 'k+1')]
    queue_command(pending, 125, 'zero')   # starts before k+1: k+1 is dropped, k kept
    assert list(pending) == [(120, 'k'), (125, 'zero')]
    queue_command(pending, 100, 'now')    # on arrival: everything queued is replaced
    assert list(pending) == [(100, 'now')]
