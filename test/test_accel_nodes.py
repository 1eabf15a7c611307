"""Acceleration limits at the nodes (issue 32), with real processes.

* filter_node refuses a bad joint limits file at start-up with one line
  naming the file, the joint and the field, and says once (WARN) when it runs
  without limits that its guarantee assumes instant velocity changes.
* command_watchdog brakes at the limits when a command runs out: one
  ``brake_step`` per period, on the command's line, down to zero.
* After SIGKILL of the filter during motion, the acceleration-limited mock
  arm (a controller sampling at 100 Hz) comes to rest along the braking
  profile, on the trajectory route and behind the watchdog, and travels no
  farther than ``core/filter/command.py`` ``verified_travel`` says.

Every wait is bounded; no assertion is on how long something took.
"""
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from cbf_filter.core.filter.command import hermite_sample, verified_travel
from cbf_filter.core.filter.execution import ramp_step, sample_times
from cbf_filter.core.robot.limits import AccelerationLimits
from cbf_filter.nodes.command_msgs import (braking_trajectory, command_expiry, trajectory_arrays,
                                           velocity_command)
from cbf_filter.nodes.filter_params import NO_LIMITS_WARNING
from rosproc import BOOT, InputLoop, probe_node, start_node, stop_node
from test_command_routes import _spin_until, _stamp

ROOT = Path(__file__).resolve().parent.parent
JOINTS = [f'joint_{i}' for i in range(1, 8)]
START = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
MS = 1_000_000
A = 2.0  # rad/s²: slow enough that a stop takes many periods
U = np.array([0.2, -0.1, 0.1, 0.15, -0.2, 0.1, 0.05])


@pytest.fixture(scope='module')
def ros():
    with probe_node('test_accel_probe') as probe:
        yield probe


# ------------------------------------------------------------------ in process
def test_ramp_step_is_exact_for_the_ramp_and_instant_without_limits():
    v, target, a = np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([2.0, 2.0])
    v1, travel = ramp_step(v, target, a, 0.25)  # reaches 0.5 at 0.25 s: travel 1/16
    assert np.allclose(v1, [0.5, 1.0]) and np.allclose(travel, [0.0625, 0.25])
    v1, travel = ramp_step(v, target, a, 1.0)  # reaches 1 at 0.5 s: 0.25 + 0.5
    assert np.allclose(v1, target) and np.allclose(travel, [0.75, 1.0])
    v1, travel = ramp_step(v, target, np.full(2, np.inf), 0.1)
    assert np.array_equal(v1, target) and np.allclose(travel, 0.1 * target)


def test_sample_times_are_the_period_multiples_inside():
    assert sample_times(5, 35, 10) == [10, 20, 30]
    assert sample_times(10, 30, 10) == [20]


def test_braking_trajectory_is_the_synchronised_stop():
    lim = AccelerationLimits(np.full(7, A), np.full(7, np.inf), 'test')
    tau = lim.braking_time(U)
    msg = braking_trajectory(JOINTS, np.array(START), U, 0, tau)
    _, t, P, V = trajectory_arrays(msg, JOINTS)
    for s in np.linspace(0.0, tau, 9):
        p, v = hermite_sample(t, P, V, s)
        assert np.allclose(v, U * (1 - s / tau)) and np.allclose(p - START, U * (s - s * s / (2 * tau)))
    assert np.allclose(P[-1] - START, U * tau / 2)
    rest = braking_trajectory(JOINTS, np.array(START), U, 0, 0.0)
    assert len(rest.points) == 1 and not any(rest.points[0].velocities)


def test_the_controller_rate_is_the_controller_managers():
    filt = yaml.safe_load((ROOT / 'config' / 'gen3_filter.yaml').read_text())
    ctl = yaml.safe_load((ROOT / 'config' / 'controllers_example.yaml').read_text())
    assert filt['/**']['ros__parameters']['controller_rate_hz'] == \
        ctl['/**/controller_manager']['ros__parameters']['update_rate']


# ------------------------------------------------------------------ start-up
BAD = {
    'missing': ('joint_7', 'joint_limits.joint_7: missing'),
    'negative': ('joint_3', 'joint_limits.joint_3.max_acceleration: must be a number > 0, '
                 'got -1.0'),
    'zero': ('joint_2', 'joint_limits.joint_2.max_acceleration: must be a number > 0, got 0'),
    'unknown': ('joint_5', 'joint_limits.joint_5.max_acceleraton: unknown key'),
}


def _limits_file(tmp_path: Path, case: str) -> Path:
    entries = {j: {'has_acceleration_limits': True, 'max_acceleration': 8.6} for j in JOINTS}
    joint = BAD[case][0]
    if case == 'missing':
        del entries[joint]
    elif case == 'negative':
        entries[joint]['max_acceleration'] = -1.0
    elif case == 'zero':
        entries[joint]['max_acceleration'] = 0
    else:
        entries[joint]['max_acceleraton'] = entries[joint].pop('max_acceleration')
        entries[joint]['has_acceleration_limits'] = False
    path = tmp_path / f'limits_{case}.yaml'
    path.write_text(yaml.safe_dump({'joint_limits': entries}))
    return path


@pytest.mark.parametrize('case', sorted(BAD))
def test_a_bad_limits_file_is_refused_at_startup(tmp_path, case):
    path = _limits_file(tmp_path, case)
    p = start_node(tmp_path, 'filter_node', '-p', f'joint_limits_file:={path}')
    assert p.wait(BOOT) == 2
    p.fh.close()
    last = p.log.read_text().strip().splitlines()[-1]
    assert last.startswith(f'[filter_node] error: {path}: {BAD[case][1]}'), last


def test_without_limits_the_filter_warns_once_and_with_them_it_names_them(ros, tmp_path):
    node, ex = ros
    seen = []
    node.create_subscription(Float64MultiArray, '/nolim/filter_node/status', seen.append, 10)
    bare = start_node(tmp_path, 'filter_node', '-r', '__ns:=/nolim', tag='_bare')
    limited = start_node(tmp_path, 'filter_node', '-r', '__ns:=/lim', '-p',
                         'joint_limits_file:=package://cbf_filter/config/gen3_joint_limits.yaml',
                         tag='_limited')
    try:
        assert _spin_until(ex, lambda: 'filtering 7 joints' in bare.log.read_text()
                           and 'filtering 7 joints' in limited.log.read_text(), BOOT)
        _spin_until(ex, lambda: False, 0.5)
    finally:
        assert stop_node(bare) == 0 and stop_node(limited) == 0
    text = bare.log.read_text()
    assert text.count(NO_LIMITS_WARNING) == 1 and '[WARN]' in text.split(NO_LIMITS_WARNING)[0] \
        .splitlines()[-1], text
    text = limited.log.read_text()
    assert NO_LIMITS_WARNING not in text, text
    assert 'acceleration limits 8.6 rad/s² (' in text and 'gen3_joint_limits.yaml)' in text, text


# ------------------------------------------------------------------ the watchdog's ramp
def test_the_watchdog_brakes_at_the_limits_when_a_command_runs_out(ros, tmp_path):
    """Expiry and timeout: after the command, one brake_step per period (the
    velocity falls by a·dt on the joint that takes longest, in proportion on
    the others: the command's direction), then zero."""
    node, ex = ros
    ns, rate = '/wdbrake', 100.0
    out = []
    node.create_subscription(Float64MultiArray, f'{ns}/forward_velocity_controller/commands',
                             lambda m: out.append(np.array(m.data)), 200)
    pub = node.create_publisher(Float64MultiArray, f'{ns}/filter_node/filtered_command', 10)
    dog = start_node(tmp_path, 'command_watchdog', '-r', f'__ns:={ns}', '-p', 'timeout:=0.3',
                     '-p', 'joint_count:=7', '-p', f'acceleration_limits:=[{A}]', '-p',
                     f'rate_hz:={rate}', gen3=False)
    lim = AccelerationLimits(np.full(7, A), np.full(7, np.inf), 'test')
    steps = int(np.ceil(lim.braking_time(U) * rate))  # 0.2/2 s at 100 Hz: 10
    try:
        assert _spin_until(ex, lambda: out and pub.get_subscription_count(), BOOT), \
            dog.log.read_text()
        for expiry in (node.get_clock().now().nanoseconds + 200 * MS, None):  # expiry, timeout
            k = len(out)
            pub.publish(velocity_command(U, expiry))
            assert _spin_until(ex, lambda: any(np.array_equal(u, U) for u in out[k:])  # noqa: B023
                               and not np.any(out[-1]), 5.0), out[k:]
            run = out[k:]
            first = next(i for i, u in enumerate(run) if np.array_equal(u, U))
            ramp = run[first + 1:]
            stop = next(i for i, u in enumerate(ramp) if not np.any(u))
            # (the last step may leave a rounding error's velocity for one more)
            assert stop in (steps - 1, steps), [np.round(u, 4) for u in ramp[:stop + 1]]
            for i, v in enumerate(ramp[:stop], start=1):  # u·(1 − i·dt/τ), every joint
                assert np.allclose(v, U * (1 - i / (rate * lim.braking_time(U))), atol=1e-9), (i, v)
            for a, b in zip([U, *ramp[:stop]], ramp[:stop + 1]):
                assert np.all(np.abs(a - b) <= A / rate + 1e-12), (a, b)
            _spin_until(ex, lambda: False, 0.2)
    finally:
        assert stop_node(dog) == 0
    log = dog.log.read_text()
    assert 'the command expired: braking to zero velocity at the acceleration limits in 0.100 s' \
        in log, log
    assert 'timeout): braking to zero velocity' in log, log


# ------------------------------------------------------------------ SIGKILL during motion
LIMITS = ('-p', f'acceleration_limits:=[{A}]', '-p', 'controller_rate_hz:=100.0')
T = 0.1  # command_validity: the full-speed horizon of every command (a loaded machine's
# late delivery must not expire the commands on their way: the bound holds for any T)
#: command_watchdog's expiry_lead: its wake-up and the transport to the arm, which a
#: loaded machine makes 10-20 ms (docs/safety.md); the travel bound is the formula's.
LEAD = 0.03
#: Input ages a loaded machine's scheduling exceeds (what is tested is the stop, not them).
AGES = ('-p', 'max_state_age:=0.25', '-p', 'command_timeout:=0.5')


class KillLoop(InputLoop):
    """mock_arm (limited, a 100 Hz controller) <- a route <- filter_node under
    ``ns``; the test publishes the nominal at 100 Hz and watches the arm."""

    def __init__(self, ros_, tmp_path, route: str) -> None:
        super().__init__(*ros_)
        ns = self.ns = f'/kill{route[0]}'
        self.states, self.cmds, self.trajs, self.execution = [], [], [], []
        self.node.create_subscription(Float64MultiArray,  # what the watchdog forwarded
                                      f'{ns}/forward_velocity_controller/commands',
                                      self.cmds.append, 200)
        self.node.create_subscription(JointState, f'{ns}/joint_states', self.states.append, 200)
        self.node.create_subscription(
            Float64MultiArray, f'{ns}/mock_arm/execution', lambda m: self.execution.append(
                dict(zip((d.label for d in m.layout.dim), m.data))), 10)
        self.node.create_subscription(JointTrajectory, f'{ns}/jtc', self.trajs.append, 50)
        self.pub = self.node.create_publisher(Float64MultiArray,
                                              f'{ns}/filter_node/nominal_command', 10)
        self.procs = {'arm': start_node(
            tmp_path, 'mock_arm', '-r', f'__ns:={ns}', '-p', f'initial_positions:={START}',
            '-p', 'command_timeout:=0.0', *LIMITS, '-r',
            f'/joint_trajectory_controller/joint_trajectory:={ns}/jtc', '-r',
            f'/forward_velocity_controller/commands:={ns}/forward_velocity_controller/commands')}
        if route == 'velocity':
            self.procs['dog'] = start_node(
                tmp_path, 'command_watchdog', '-r', f'__ns:={ns}', '-p', 'joint_count:=7',
                '-p', f'expiry_lead:={LEAD}', '-p', f'acceleration_limits:=[{A}]', gen3=False)
        self.procs['filter'] = start_node(
            tmp_path, 'filter_node', '-r', f'__ns:={ns}', '-p', f'command_out_type:={route}',
            '-p', f'command_validity:={T}', *LIMITS, *AGES, '-r',
            f'{ns}/filter_node/filtered_trajectory:={ns}/jtc')

    def publish_inputs(self) -> None:
        self.pub.publish(Float64MultiArray(data=U.tolist()))

    def stop(self) -> None:
        for p in self.procs.values():
            stop_node(p)

    def counts(self) -> dict:
        """The arm's newest ~/execution counts (after a new one arrived)."""
        k = len(self.execution)
        assert self.wait(lambda: len(self.execution) > k, 5.0)
        return self.execution[-1]

    def q_at(self, t_ns: int) -> np.ndarray:
        """The arm's position at ``t_ns``, interpolated between its joint states."""
        ts = np.array([_stamp(s) for s in self.states], dtype=float)
        Q = np.array([s.position for s in self.states])
        return np.array([np.interp(t_ns, ts, Q[:, j]) for j in range(Q.shape[1])])


# Alone (after the two-worker part, in one process): the mock arm's integration steps
# and the joint states the travel is read from follow the wall clock; beside a second
# worker the measured travel of a clean-clone run exceeded the verified one by 1-3 %.
@pytest.mark.alone
@pytest.mark.parametrize('route', ['trajectory', 'velocity'])
def test_after_sigkill_the_arm_brakes_along_the_profile_within_the_verified_travel(
        ros, tmp_path, route):
    loop = KillLoop(ros, tmp_path, route)
    lim = AccelerationLimits(np.full(7, A), np.full(7, np.inf), 'test')
    try:
        assert loop.wait(lambda: loop.states and np.allclose(loop.states[-1].velocity, U,
                                                             atol=1e-9), 2 * BOOT), \
            '\n'.join(p.log.read_text()[-1500:] for p in loop.procs.values())
        loop.procs['filter'].send_signal(signal.SIGKILL)
        loop.procs['filter'].wait(10)
        loop.publishing = False
        k = len(loop.states)
        assert loop.wait(lambda: len(loop.states) > k + 5 and all(  # at rest, and stays
            not np.any(s.velocity) for s in loop.states[-5:]), 10.0), loop.states[-1]
        # the last command and when it started
        if route == 'trajectory':
            # the newest trajectory the arm took (the test may not have received the
            # filter's last ones: a killed writer cannot resend what it lost)
            start = int(round(loop.counts()['last_trajectory_start'] * 1e9))
            sent = [m for m in loop.trajs if abs(trajectory_arrays(m, JOINTS)[0] - start) < 1000]
            assert sent or np.allclose(trajectory_arrays(loop.trajs[-1], JOINTS)[2][0], U,
                                       atol=A * 0.01), 'the test lost the last trajectories'
            _, times, P, V = trajectory_arrays((sent or loop.trajs)[-1], JOINTS)
            u = V[0]
            slopes = np.abs(np.diff(V, axis=0)) / np.diff(times)[:, None]
            assert np.all(slopes <= A * (1 + 1e-9)), slopes  # its way to rest: within a
        else:
            # the last command the watchdog forwarded (with its expiry), from the live
            # watchdog: the test may have lost the killed filter's last ones
            msg = [m for m in loop.cmds if command_expiry(m) is not None][-1]
            u = np.array(msg.data)
            start = command_expiry(msg) - int(round(T * 1e9))
        # free space: the nominal, cruising (within the rate box of a lagging arm)
        assert np.allclose(u, U, atol=A * 0.01), u
        after = [s for s in loop.states if _stamp(s) >= start]
        rest = np.array(after[-1].position)
        travel = rest - loop.q_at(start)
        S = verified_travel(u, T, lim, 0.01)
        assert np.all(np.abs(travel) <= np.abs(u) * S + 1e-6), (travel / u, S, [
            (round((_stamp(x) - start) / 1e6, 1), x.velocity[0], x.position[0])
            for x in loop.states if _stamp(x) >= start - 50 * MS])
        # a ramp, not a step: the speed falls through many states, never rising again
        speed = np.array([np.abs(s.velocity) for s in after])
        top = int(np.argmax(speed.sum(axis=1)))
        assert np.all(np.diff(speed[top:], axis=0) <= 1e-9), speed[top:]
        braking = [v for v in speed[top:] if 0 < v.max() < 0.9 * np.abs(U).max()]
        assert len(braking) >= 3, speed[top:]
        print(f'\n{route} route after SIGKILL: travel from the last command\'s start '
              f'{np.max(np.abs(travel) / np.abs(u)) * 1e3:.1f} ms x u (verified {S * 1e3:.1f} '
              f'ms x u), {len(braking)} braking joint states')
    finally:
        loop.stop()
    arm_log = loop.procs['arm'].log.read_text()
    line = next(ln for ln in arm_log.splitlines() if 'mock_arm: exiting' in ln)
    executed = float(line.split('rad/s², executed ', 1)[1].split(' ', 1)[0])
    assert executed <= A * (1 + 1e-9), line  # the arm never faster than its limits
    print(line.split('; peak ', 1)[-1])


@pytest.mark.alone
def test_when_the_nominal_goes_stale_the_filter_brakes_at_the_limits_on_the_trajectory_route(
        ros, tmp_path):
    """The nominal stops (its publisher gone quiet): after command_timeout the
    filter's ticks are stale and each sends one period of the stop from the
    last command (``TickMixin.held``) as a trajectory that ramps in from the
    plan: the arm slows through many joint states, never speeding up, and the
    controller's input changes by at most ``a`` per update all along (the
    mock's peak commanded acceleration), the executed one too."""
    loop = KillLoop(ros, tmp_path, 'trajectory')
    try:
        assert loop.wait(lambda: loop.states and np.allclose(loop.states[-1].velocity, U,
                                                             atol=1e-9), 2 * BOOT), \
            '\n'.join(p.log.read_text()[-1500:] for p in loop.procs.values())
        loop.publishing = False
        k = len(loop.states)
        assert loop.wait(lambda: len(loop.states) > k + 5 and all(
            not np.any(s.velocity) for s in loop.states[-5:]), 10.0), loop.states[-1]
        speed = np.array([np.abs(s.velocity) for s in loop.states[k:]])
        top = int(np.argmax(speed.sum(axis=1)))
        assert np.all(np.diff(speed[top:], axis=0) <= 1e-9), speed[top:]
        braking = [v for v in speed[top:] if 0 < v.max() < 0.9 * np.abs(U).max()]
        assert len(braking) >= 3, speed[top:]
        counts = loop.counts()
    finally:
        loop.stop()
    # A trajectory continues the one before at its stamp; one that reaches the
    # controller after its stamp is joined mid-way, where the two (each changing
    # by at most a) differ by up to 2a·late: one update of P then asks for up to
    # a·(1 + 2·late/P). The mock measures how late trajectories arrived.
    late = counts['trajectory_latest_join']
    assert counts['peak_commanded_acceleration'] <= A * (1.01 + 2.0 * late / 0.01), counts
    assert counts['peak_acceleration'] <= A * (1 + 1e-9), counts
    print(f"\nstale nominal: peak commanded acceleration "
          f"{counts['peak_commanded_acceleration']:.6g} rad/s² (limit {A}), latest join "
          f"{late * 1e3:.2f} ms")
    log = loop.procs['filter'].log.read_text()
    assert 'stale' in log and 'nominal command' in log, log[-2000:]
