"""The arm side of the command's validity (issue 19), with real processes.

* command_watchdog zeroes a Float64MultiArray command at the expiry it
  carries (not one timeout later), after forwarding it with its expiry; a
  command that arrives expired is not forwarded; diagnostics say why; a
  ``joint_count`` that disagrees with ``joints`` stops it at start-up.
* mock_arm runs a JointTrajectory as joint_trajectory_controller does: it
  travels the trajectory's own travel and is at rest by its end; a newer
  trajectory replaces the older; one that ends in the past is rejected.
* mock_arm runs a Float64MultiArray as a forward command controller does
  (held until the next), and ``~/execution`` counts the time it ran past the
  command's expiry.

Every wait is bounded. The only time bounds asserted are orders of magnitude
apart from what they tell apart (a zero 5 s timeout vs. a 50 ms expiry).
"""
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from cbf_filter.core.filter.command import ValidityProfile
from cbf_filter.nodes.command_msgs import command_expiry, trajectory_command, velocity_command
from rosproc import start_node, stop_node
from test_nodes import JOINTS, START, ros  # noqa: F401 (ros: the probe's fixture)

MS = 1_000_000
U = np.array([0.2, -0.1, 0.1, 0.15, -0.2, 0.1, 0.05])


def _now(node) -> int:
    return node.get_clock().now().nanoseconds


def _spin_until(ex, pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.002)
        if pred():
            return True
    return False


def _values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def _level(status) -> int:
    return status.level if isinstance(status.level, int) else ord(status.level)


# ------------------------------------------------------------------ watchdog
@pytest.mark.parametrize('lead', [0.0, 0.02])
def test_watchdog_zeroes_a_command_at_its_expiry(ros, tmp_path, lead):
    node, ex = ros
    ns = f'/wdexp{int(lead * 1000)}'
    lead_ns = int(lead * 1e9)
    out, diag = [], []  # (receive time [ns, ROS clock], data, expiry)
    node.create_subscription(
        Float64MultiArray, f'{ns}/forward_velocity_controller/commands',
        lambda m: out.append((_now(node), np.array(m.data), command_expiry(m))), 100)
    name = f'{ns}/command_watchdog: command watchdog'
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: diag.extend(s for s in m.status if s.name == name), 50)
    pub = node.create_publisher(Float64MultiArray, f'{ns}/filter_node/filtered_command', 10)
    dog = start_node(tmp_path, 'command_watchdog', '-r', f'__ns:={ns}', '-p', 'timeout:=5.0',
                     '-p', 'joint_count:=7', '-p', f'expiry_lead:={lead}', gen3=False)
    try:
        # up: zeros before the first command (joint_count is known), WARN 'waiting'
        assert _spin_until(ex, lambda: out and diag and pub.get_subscription_count(), 30.0), \
            dog.log.read_text()
        assert _level(diag[-1]) == 1 and diag[-1].message.startswith('waiting'), diag[-1]
        late, wd_late = [], []
        for i in range(5):
            # valid long enough (less the lead) to arrive in time on a loaded machine
            expiry = _now(node) + 250 * MS
            k = len(out)
            pub.publish(velocity_command(U, expiry))
            assert _spin_until(ex, lambda: any(t > expiry for t, _, _ in out[k:]), 3.0)  # noqa: B023
            _spin_until(ex, lambda: False, 0.05)
            fwd = [(t, u, e) for t, u, e in out[k:] if np.allclose(u, U)]
            assert fwd and fwd[0][2] == expiry, out[k:]  # forwarded, with its expiry
            assert all(t < expiry for t, _, _ in fwd), 'forwarded after its expiry'
            # (zeros sent at rate_hz before the command may arrive just after k: one
            # publisher's messages arrive in order, so those come before it)
            zeros = [t for t, u, _ in out[k:] if not np.any(u) and t > fwd[0][0]]
            assert zeros, out[k:]
            # the watchdog zeroes at the expiry (less the lead): on its clock (= ours) never
            # before it, and well before the 5 s timeout
            assert expiry - lead_ns <= zeros[0] < expiry + 1000 * MS, (zeros[0] - expiry) / MS
            late.append((zeros[0] - expiry) / MS)
            assert _spin_until(ex, lambda: _values(diag[-1])['zeroed_at_expiry'] == str(i + 1),  # noqa: B023
                               3.0), diag[-1]
            assert 'expired' in diag[-1].message, diag[-1]
            wd_late.append(float(_values(diag[-1])['zero_late_ms_last']))
            _spin_until(ex, lambda: False, 0.1)
        assert _level(diag[-1]) == 1, diag[-1]
        forwarding = [d for d in diag if d.message.startswith('forwarding')]
        assert len(forwarding) >= 5 and all(_level(d) == 0 for d in forwarding), forwarding
        print(f'\nwatchdog, expiry_lead {lead:g} s: zero received {np.median(late):.2f} ms '
              f'(median), {max(late):.2f} ms (max) after the expiry, 5 commands; published '
              f'(its own count) {np.median(wd_late):.2f} / {max(wd_late):.2f} ms after its '
              'deadline')
        # an expired command is not forwarded; a refused one makes diagnostics ERROR
        k = len(out)
        pub.publish(velocity_command(U, _now(node) - 10 * MS))
        assert _spin_until(ex, lambda: len(out) > k + 2, 3.0)
        assert not any(np.any(u) for _, u, _ in out[k:]), out[k:]
        pub.publish(Float64MultiArray(data=[0.1] * 6))
        assert _spin_until(ex, lambda: _level(diag[-1]) == 2, 3.0), diag[-1]
        assert 'refused' in diag[-1].message and '6 values' in diag[-1].message
    finally:
        assert stop_node(dog) == 0
    log = dog.log.read_text()
    assert 'the command expired: publishing zero velocity' in log, log
    assert 'not forwarded' in log and 'Traceback' not in log


def test_watchdog_joint_count_must_match_joints(tmp_path):
    dog = start_node(tmp_path, 'command_watchdog', '-p', 'joint_count:=6', '-p',
                     'joints:=[a, b, c, d, e, f, g]', gen3=False)
    assert dog.wait(30) == 2
    dog.fh.close()
    lines = dog.log.read_text().strip().splitlines()
    assert lines[-1] == ("[command_watchdog] error: parameter 'joint_count' is 6 but 'joints' "
                         'names 7 joints (a, b, c, d, e, f, g)'), lines


# ------------------------------------------------------------------ mock_arm
class Arm:
    """A mock_arm process with its command topics under ``ns`` and the test's
    subscriptions to its joint_states and ~/execution."""

    def __init__(self, ros_, tmp_path, ns: str, *params: str) -> None:
        self.node, self.ex = ros_
        self.states, self.execution = [], []
        self.node.create_subscription(JointState, f'{ns}/joint_states', self.states.append, 100)
        self.node.create_subscription(
            Float64MultiArray, f'{ns}/mock_arm/execution',
            lambda m: self.execution.append(
                dict(zip((d.label for d in m.layout.dim), m.data))), 10)
        self.traj = self.node.create_publisher(JointTrajectory, f'{ns}/jtc', 10)
        self.vel = self.node.create_publisher(Float64MultiArray, f'{ns}/fvc', 10)
        self.p = start_node(tmp_path, 'mock_arm', '-r', f'__ns:={ns}', '-p',
                            f'initial_positions:={START}', '-r',
                            f'/joint_trajectory_controller/joint_trajectory:={ns}/jtc', '-r',
                            f'/forward_velocity_controller/commands:={ns}/fvc', *params)
        assert self.spin(lambda: self.states and self.execution and self.traj
                         .get_subscription_count() and self.vel.get_subscription_count(), 60.0), \
            self.p.log.read_text()

    def spin(self, pred, timeout: float) -> bool:
        return _spin_until(self.ex, pred, timeout)

    def state_at(self, t_ns: int):
        """The first joint state stamped at or after ``t_ns``."""
        assert self.spin(lambda: _stamp(self.states[-1]) >= t_ns, 5.0)
        return next(s for s in self.states if _stamp(s) >= t_ns)

    def counts(self) -> dict:
        k = len(self.execution)
        assert self.spin(lambda: len(self.execution) > k, 3.0)
        return self.execution[-1]


def _stamp(js) -> int:
    return js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec


def _q(js):
    return np.array(js.position)


def _still_between(arm: Arm, t0: int, t1: int) -> bool:
    """At rest from ``t0`` to ``t1``: every joint state stamped in [t0, t1] has the
    position of the first, and all after the first have velocity 0 (the first
    may report the average velocity of a step that ended at or after t0)."""
    arm.state_at(t1)
    got = [s for s in arm.states if t0 <= _stamp(s) <= t1]
    return len(got) > 1 and all(not np.any(s.velocity) for s in got[1:]) and all(
        np.array_equal(_q(s), _q(got[0])) for s in got)


def test_mock_arm_runs_trajectories_as_joint_trajectory_controller(ros, tmp_path):
    arm = Arm(ros, tmp_path, '/jtc')
    node = arm.node
    try:
        # 1. stamp 0 (start on arrival): exactly the profile's travel, then at rest
        prof = ValidityProfile(0.3, 0.1)
        q0 = _q(arm.states[-1])
        t_pub = _now(node)
        arm.traj.publish(trajectory_command(JOINTS, q0, U, 0, prof))
        assert arm.spin(lambda: np.allclose(arm.states[-1].velocity, U), 3.0)
        assert _still_between(arm, t_pub + 400 * MS, t_pub + 700 * MS), arm.states[-1]
        assert np.allclose(_q(arm.states[-1]) - q0, U * prof.travel(prof.validity), atol=1e-9)
        # 2. a long trajectory replaced by a short one going back: at rest by the short
        #    one's end, and the long one does not come back
        long_ = ValidityProfile(2.0, 0.1)
        t_a = _now(node)
        arm.traj.publish(trajectory_command(JOINTS, _q(arm.states[-1]), U, t_a, long_))
        assert arm.spin(lambda: np.allclose(arm.states[-1].velocity, U), 3.0)
        arm.spin(lambda: False, 0.2)
        t_b = _now(node)
        arm.traj.publish(trajectory_command(JOINTS, _q(arm.states[-1]), -U, t_b, prof))
        assert arm.spin(lambda: np.allclose(arm.states[-1].velocity, -U), 3.0)
        end_b = t_b + int(prof.validity * 1e9)
        assert _still_between(arm, end_b, t_a + 2300 * MS), \
            [(_stamp(s) - end_b, s.velocity) for s in arm.states[-3:]]
        # 3. rejected, the arm stays as it was: ends in the past, or does not end at rest
        still = _q(arm.states[-1])
        arm.traj.publish(trajectory_command(JOINTS, still, U, _now(node) - 1000 * MS, prof))
        moving_end = trajectory_command(JOINTS, still, U, 0, prof)
        moving_end.points[-1].velocities = [0.1] * 7
        arm.traj.publish(moving_end)
        assert arm.spin(lambda: arm.execution[-1]['trajectories_rejected'] == 2, 3.0)
        t = _now(node)
        assert _still_between(arm, t, t + 200 * MS) and np.array_equal(_q(arm.states[-1]), still)
        c = arm.counts()
        assert c['trajectories'] == 3 and c['trajectory_steps_past_end'] == 0, c
    finally:
        assert stop_node(arm.p) == 0
    log = arm.p.log.read_text()
    assert 'before it arrived: rejected' in log and 'must end at rest' in log, log
    assert 'mock_arm: exiting: ' in log and 'past their end 0 steps' in log, log


def test_mock_arm_holds_a_velocity_command_and_counts_it_past_its_expiry(ros, tmp_path):
    """command_timeout 0: a forward command controller, which runs the last
    command until the next; NaN dropped, wrong length refused (logged once)."""
    arm = Arm(ros, tmp_path, '/fvc', '-p', 'command_timeout:=0.0')
    node = arm.node
    try:
        expiry = _now(node) + 50 * MS
        arm.vel.publish(velocity_command(U, expiry))
        assert arm.spin(lambda: np.allclose(arm.states[-1].velocity, U), 3.0)
        arm.vel.publish(Float64MultiArray(data=[float('nan')] * 7))
        arm.vel.publish(Float64MultiArray(data=[0.0] * 6))
        arm.vel.publish(Float64MultiArray(data=[0.0] * 8))
        arm.spin(lambda: False, 0.8)
        assert np.allclose(arm.states[-1].velocity, U), arm.states[-1]  # still running
        c = arm.counts()
        assert c['velocity_dropped'] == 1 and c['velocity_refused'] == 2, c
        run = (_stamp(arm.states[-1]) - expiry) / 1e9  # executed past the expiry, so far
        assert c['velocity_steps_past_expiry'] > 0.5 * run * 100, (c, run)
        assert 0.5 * run < c['velocity_seconds_past_expiry'] <= run + 0.2, (c, run)
        arm.vel.publish(velocity_command(np.zeros(7), None))
        assert arm.spin(lambda: not np.any(arm.states[-1].velocity), 3.0)
        before = arm.counts()
        arm.spin(lambda: False, 0.3)
        after = arm.counts()
        assert after['velocity_steps_past_expiry'] == before['velocity_steps_past_expiry']
        assert after['steps'] > before['steps']
    finally:
        assert stop_node(arm.p) == 0
    log = arm.p.log.read_text()
    assert log.count('has 6 values, expected 7') + log.count('has 8 values') == 1, log
    assert 'controller manager deactivates' in log and 'dropped' in log
    line = next(ln for ln in log.splitlines() if 'mock_arm: exiting: ' in ln)
    assert 'past their expiry 0 steps' not in line, line
    print(f'\n{line}')


@pytest.mark.parametrize('timeout', [0.1])
def test_mock_arm_command_timeout_still_stops_a_velocity_command(ros, tmp_path, timeout):
    """The driver-side stand-in (the default): a single command runs ~timeout s."""
    arm = Arm(ros, tmp_path, '/fvt', '-p', f'command_timeout:={timeout}')
    try:
        q0 = _q(arm.states[-1])
        arm.vel.publish(velocity_command(U, None))
        assert arm.spin(lambda: np.allclose(arm.states[-1].velocity, U), 3.0)
        assert arm.spin(lambda: not np.any(arm.states[-1].velocity), 3.0)
        travel = _q(arm.states[-1]) - q0
        assert np.allclose(travel, U * timeout, rtol=0.35), travel / U
        assert arm.counts()['velocity_timeouts'] == 1
    finally:
        assert stop_node(arm.p) == 0


def test_mock_arm_latency_lag_and_noise_still_apply(ros, tmp_path):
    """latency 0.2 s: nothing moves before it; lag_tau 0.05 s: the velocity
    approaches the command; noise_std: the published positions scatter at rest."""
    arm = Arm(ros, tmp_path, '/fvl', '-p', 'command_timeout:=0.0', '-p', 'latency:=0.2', '-p',
              'lag_tau:=0.05', '-p', 'noise_std:=0.001')
    node = arm.node
    try:
        arm.spin(lambda: False, 0.2)
        rest = [_q(s) for s in arm.states[-10:]]
        assert np.std(rest, axis=0).min() > 1e-5, rest  # noise on the positions
        t_pub = _now(node)
        arm.vel.publish(velocity_command(U, None))
        late = arm.state_at(t_pub + 900 * MS)
        early = [s for s in arm.states if t_pub <= _stamp(s) < t_pub + 190 * MS]
        assert early and all(not np.any(s.velocity) for s in early), early[-1]
        moving = [s for s in arm.states if _stamp(s) > t_pub + 200 * MS]
        first = next(s for s in moving if np.any(s.velocity))
        v = np.array(first.velocity)
        assert np.all(np.abs(v) < 0.9 * np.abs(U)), v  # the lag: not at once
        assert np.allclose(late.velocity, U, rtol=1e-3), late.velocity  # 14 time constants
    finally:
        assert stop_node(arm.p) == 0
