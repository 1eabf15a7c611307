"""A safety component's integrity (issue 14), with real nodes over real DDS.

* Run-time parameter changes only tighten filter_node unless it was started
  with ``allow_runtime_relaxation``; ``passthrough`` needs
  ``allow_passthrough``; every accepted change is logged at WARN and listed
  in /diagnostics.
* The last command filter_node publishes is zero: after SIGINT, SIGTERM (real
  processes), ``rclpy.shutdown()`` from another thread and an uncaught error
  (in-process, the node class and ``process.run``).
* command_watchdog between filter_node and the arm brings the command to
  zero when filter_node is killed with SIGKILL.

Every wait is bounded; nothing here asserts on timing.
"""
import os
import signal
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.status import STATUS_FIELDS
from rosproc import EVENTUALLY, gen3_overrides, start_node, stop_node
from test_nodes import START, Probe, is_zero, ros  # noqa: F401 (ros: the probe's fixture)

COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
VLIM = np.array([1.3963] * 4 + [1.2218] * 3)  # gen3 URDF velocity limits
U = np.full(7, 0.2)


def _up(probe: Probe, p, u=U) -> None:
    probe.q, probe.u = probe.joint_state(START), u
    assert probe.wait(lambda: probe.cmds or p.poll() is not None, 60.0), 'no command'
    assert p.poll() is None, p.log.read_text()


def _values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


def _last(probe: Probe) -> dict:
    """The key/values of the newest diagnostics status received ({} before any)."""
    return _values(probe.diag[-1]) if probe.diag else {}


def _level(status) -> int:
    return status.level if isinstance(status.level, int) else ord(status.level)


def _warn_lines(p, text: str) -> list[str]:
    return [ln for ln in p.log.read_text().splitlines() if text in ln]


def _bounded_by(scale: float):
    return lambda c: np.allclose(np.abs(c), scale * VLIM, atol=1e-3)


# ------------------------------------------------------------ run-time changes
WEAKER = [('method', 'passthrough'), ('method', 'linearized_sdf'), ('command_timeout', 10.0),
          ('risk', 0.99), ('velocity_scale', 1.0), ('kappa', 200.0), ('samples', 100)]
STRICTER = [('velocity_scale', 0.4), ('risk', 0.1), ('kappa', 50.0), ('samples', 1000),
            ('command_timeout', 0.09)]
LOGGED = ['velocity_scale 0.5 -> 0.4', 'risk 0.2 -> 0.1', 'kappa 100 -> 50', 'samples 0 -> 1000',
          'command_timeout 0.1 -> 0.09']


def _tighten(probe: Probe, p) -> None:
    """The STRICTER changes are accepted, logged at WARN and in diagnostics."""
    for name, value in STRICTER:
        (r,) = probe.set_params(**{name: value})
        assert r.successful, (name, value, r.reason)
    assert probe.wait_cmd(_bounded_by(0.4), 5.0), probe.last_cmd()
    for text in LOGGED:
        assert probe.wait(lambda: _warn_lines(p, text), 5.0), f'no log line with {text!r}'  # noqa: B023
        (line,) = _warn_lines(p, text)
        assert line.startswith('[WARN]') and 'parameters changed at run time' in line, line
    assert probe.wait(lambda: all(t in _last(probe).get('runtime_changes', '')
                                  for t in LOGGED), 5.0), _last(probe)


def test_runtime_changes_only_tighten_by_default(ros, tmp_path):
    probe = Probe(*ros, ns='/strict')
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/strict', '-p', 'velocity_scale:=0.5')
    try:
        _up(probe, p, u=np.full(7, 2.0))
        assert probe.wait_cmd(_bounded_by(0.5), 5.0), probe.last_cmd()
        for name, value in WEAKER + [('use_sim_time', True)]:
            (r,) = probe.set_params(**{name: value})
            assert not r.successful, (name, value)
            assert f"'{name}'" in r.reason, r.reason
            flag = 'allow_passthrough' if value == 'passthrough' else 'allow_runtime_relaxation'
            assert name == 'use_sim_time' or flag in r.reason, r.reason
        assert probe.wait(lambda: _warn_lines(p, "parameter change refused: parameter 'kappa'"),
                          5.0)
        assert all(ln.startswith('[WARN]') for ln in _warn_lines(p, 'parameter change refused'))
        # nothing was taken: the old bound holds, state fast, no change listed
        assert probe.wait_cmd(_bounded_by(0.5), EVENTUALLY), probe.last_cmd()
        assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['fast'], EVENTUALLY)
        # (the first diagnostics can arrive after the first commands on a loaded machine)
        assert probe.wait(lambda: _last(probe).get('runtime_changes') == 'none', EVENTUALLY), \
            _last(probe)
        _tighten(probe, p)
        assert _level(probe.diag[-1]) == 0, probe.diag[-1].message  # tightening is no warning
    finally:
        assert stop_node(p) == 0
    assert 'Traceback' not in p.log.read_text()


def test_runtime_relaxation_only_with_the_flag(ros, tmp_path):
    probe = Probe(*ros, ns='/relax')
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/relax', '-p', 'velocity_scale:=0.5',
                   '-p', 'allow_runtime_relaxation:=true')
    try:
        _up(probe, p, u=np.full(7, 2.0))
        _tighten(probe, p)
        for name, value in WEAKER:
            (r,) = probe.set_params(**{name: value})
            if value == 'passthrough':  # needs its own start-up flag too
                assert not r.successful and 'allow_passthrough' in r.reason, r.reason
            else:
                assert r.successful, (name, value, r.reason)
        assert probe.wait_cmd(_bounded_by(1.0), 5.0), probe.last_cmd()
        line = next(iter(_warn_lines(p, 'velocity_scale 0.4 -> 1')), '')
        assert line.startswith('[WARN]') and 'LOOSER' in line, line
        # stricter again: taken, but diagnostics stay at WARN until restart
        (r,) = probe.set_params(velocity_scale=0.3)
        assert r.successful, r.reason
        assert probe.wait_cmd(_bounded_by(0.3), 5.0), probe.last_cmd()
        assert probe.wait(lambda: 'velocity_scale 1 -> 0.3' in
                          _last(probe).get('runtime_changes', ''), 5.0)
        d = probe.diag[-1]
        assert _level(d) == 1 and 'loosened at run time' in d.message, d.message
        # STRICTER, WEAKER less passthrough, velocity_scale 0.3
        assert int(_values(d)['runtime_change_count']) == len(STRICTER) + len(WEAKER) - 1 + 1
    finally:
        assert stop_node(p) == 0


def test_passthrough_needs_its_flag(ros, tmp_path):
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/pt0', '-p', 'method:=passthrough',
                   tag='refused')
    try:
        rc = p.wait(60)
    finally:
        stop_node(p)
    log = p.log.read_text()
    errors = [ln for ln in log.splitlines() if 'error' in ln]
    assert rc == 2 and len(errors) == 1 and 'allow_passthrough' in errors[0], log

    probe = Probe(*ros, ns='/pt')
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/pt', '-p', 'method:=passthrough',
                   '-p', 'allow_passthrough:=true')
    try:
        _up(probe, p)
        assert probe.wait(lambda: probe.status and
                          probe.status[-1][COL['state']] == STATE_CODES['passthrough'], 5.0)
        (r,) = probe.set_params(method='sampled_cbf')  # stricter: no flag needed
        assert r.successful, r.reason
        assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['fast'], 5.0)
        assert probe.wait(lambda: 'sampled_cbf' in _last(probe).get('method', ''), 5.0)
        d = probe.diag[-1]
        assert _level(d) == 1 and 'started unfiltered' in d.message, d.message
        (r,) = probe.set_params(method='passthrough')  # looser: refused without the other flag
        assert not r.successful and 'allow_runtime_relaxation' in r.reason, r.reason
    finally:
        assert stop_node(p) == 0


# ----------------------------------------------------------- the way out
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_ends_with_zero(ros, tmp_path, sig):
    ns = f'/{sig.name.lower()}'
    probe = Probe(*ros, ns=ns)
    p = start_node(tmp_path, 'filter_node', '-r', f'__ns:={ns}')
    try:
        _up(probe, p)
        assert probe.wait_cmd(lambda c: np.allclose(c, U), 5.0)
        p.send_signal(sig)
        assert probe.wait(lambda: p.poll() is not None, 20.0), 'did not exit'
        probe.spin(0.5)  # anything still on the way
    finally:
        rc = stop_node(p)
    assert rc == 0, p.log.read_text()
    moving = [k for k, (_, c) in enumerate(probe.cmds) if np.allclose(c, U)]
    assert moving and is_zero(probe.last_cmd()), probe.cmds[-5:]
    zeros = len(probe.cmds) - 1 - max(k for k, (_, c) in enumerate(probe.cmds) if not is_zero(c))
    print(f'\n{sig.name}: the last {zeros} commands received are zero')
    log = p.log.read_text()
    assert 'exiting: zero velocity published 3 times' in log, log


def _spin_in_thread(ex):
    def spin():
        try:
            ex.spin()
        except ExternalShutdownException:
            pass
    t = threading.Thread(target=spin, daemon=True)
    t.start()
    return t


def test_rclpy_shutdown_ends_with_zero(ros):
    """``rclpy.shutdown()`` called while the node ticks in another thread."""
    from cbf_filter.nodes.filter_node import FilterNode

    probe = Probe(*ros, ns='/inproc')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = FilterNode(context=ctx, namespace='/inproc', parameter_overrides=gen3_overrides())
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t = _spin_in_thread(ex)
    try:
        probe.q, probe.u = probe.joint_state(START), U
        assert probe.wait_cmd(lambda c: np.allclose(c, U), 20.0), probe.last_cmd()
        rclpy.shutdown(context=ctx)
        t.join(10.0)
        assert not t.is_alive()
        probe.spin(0.5)
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    assert is_zero(probe.last_cmd()), probe.cmds[-5:]
    assert node.out.cmd.stopped


def test_uncaught_error_ends_with_zero(ros):
    """An exception out of a callback ends ``process.run`` (the nodes' main)
    with zero velocity as the last command."""
    from cbf_filter.nodes.filter_node import FilterNode
    from cbf_filter.nodes.process import run

    class Failing(FilterNode):
        ticks = 0

        def tick(self):
            super().tick()
            if self.inputs.u_nom is not None:
                Failing.ticks += 1
                if Failing.ticks == 30:
                    raise RuntimeError('injected')

    probe = Probe(*ros, ns='/failing')
    probe.q, probe.u = probe.joint_state(START), U
    done = threading.Event()

    def feed():
        while not done.is_set():
            probe.spin(0.05)

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    # run() puts its (this) thread under SCHED_FIFO (thread_priority 50) as a
    # node's process does; restored after, else the rest of this test process
    # runs real-time and its CPU-bound tests starve everything else on the cores.
    sched = os.sched_getscheduler(0), os.sched_getparam(0)
    t = threading.Thread(target=feed, daemon=True)
    t.start()
    try:
        with pytest.raises(RuntimeError, match='injected'):
            run(lambda: Failing(namespace='/failing', parameter_overrides=gen3_overrides()),
                'filter_node', [])
    finally:
        done.set()
        t.join(5.0)
        for s, h in handlers.items():
            signal.signal(s, h)
        os.sched_setscheduler(0, *sched)
    probe.spin(0.5)
    assert any(np.allclose(c, U) for _, c in probe.cmds), 'never commanded motion'
    assert is_zero(probe.last_cmd()), probe.cmds[-5:]


# ------------------------------------------------------------------ watchdog
def test_watchdog_stops_the_arm_when_the_filter_is_killed(ros, tmp_path):
    """mock_arm (holding its last command for 10 s, like a forward command
    controller) <- command_watchdog <- filter_node <- the test's nominal.
    SIGKILL of filter_node mid-motion: the watchdog's output and the arm's
    velocity go to zero."""
    node, ex = ros
    ns, timeout = '/wd', 0.2
    out, vel = [], []
    node.create_subscription(Float64MultiArray, f'{ns}/forward_velocity_controller/commands',
                             lambda m: out.append((time.monotonic(), np.array(m.data))), 100)
    node.create_subscription(JointState, f'{ns}/joint_states',
                             lambda m: vel.append((time.monotonic(), np.array(m.velocity))), 100)
    probe = Probe(node, ex, ns=ns)
    procs = [start_node(tmp_path, 'mock_arm', '-r', f'__ns:={ns}', '-p', 'command_timeout:=10.0',
                        '-p', f'initial_positions:={START}', '-r',
                        f'/forward_velocity_controller/commands:={ns}/forward_velocity_controller'
                        '/commands'),
             start_node(tmp_path, 'command_watchdog', '-r', f'__ns:={ns}', '-p',
                        f'timeout:={timeout}'),
             start_node(tmp_path, 'filter_node', '-r', f'__ns:={ns}')]
    arm, dog, filt = procs
    try:
        probe.u = U  # the nominal; joint_states come from mock_arm
        moving = lambda: vel and np.allclose(vel[-1][1], U)  # noqa: E731
        assert probe.wait(moving, 60.0), (vel[-1:], out[-1:], filt.log.read_text()[-500:])
        filt.kill()
        t_kill = time.monotonic()
        filt.wait(10)
        assert probe.wait(lambda: out and is_zero(out[-1][1]) and vel
                          and np.all(vel[-1][1] == 0.0), 20.0), (out[-1:], vel[-1:])
        probe.spin(timeout)  # (what the filter sent before it died is through)
        k = len(out)
        probe.spin(5 * timeout)  # and it stays zero, published at its rate
        assert len(out) - k >= 3 and all(is_zero(u) for _, u in out[k:]), out[k:][-3:]
        last_moving = max(t for t, u in out if not is_zero(u))
        t_zero = min(t for t, u in out if t > last_moving)
        print(f'\nwatchdog (timeout {timeout} s): zero {1e3 * (t_zero - last_moving):.0f} ms '
              f'after the last forwarded command, {1e3 * (t_zero - t_kill):.0f} ms after SIGKILL')
    finally:
        for p in procs:
            stop_node(p)
    assert 'publishing zero velocity' in dog.log.read_text()
