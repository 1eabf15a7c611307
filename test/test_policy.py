"""The filter node's ROS-free decisions (cbf_filter/nodes/policy.py): the
run-time change policy, the overrun accounting and the state log."""
from __future__ import annotations

import math

import pytest

from cbf_filter.core.filter.safety_filter import FilterConfig
from cbf_filter.nodes.filter_params import RUNTIME, SPECS
from cbf_filter.nodes.policy import OverrunMonitor, RuntimePolicy, StateLog, reason_kind
from cbf_filter.nodes.throttle import Throttle


class Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, message: str) -> None:
        self.lines.append(message)


def policy(**flags) -> RuntimePolicy:
    kw = dict(allow_passthrough=False, allow_relaxation=False, method='sampled_cbf')
    kw.update(flags)
    return RuntimePolicy(SPECS, RUNTIME, **kw)


@pytest.fixture
def config() -> FilterConfig:
    return FilterConfig(method='sampled_cbf', risk=0.2, samples=0).validate()


def test_stricter_change_is_taken_and_recorded(config):
    p = policy()
    d = p.decide(config, 0.2, {'risk': 0.1, 'command_timeout': 0.1}, None, 3.25)
    assert d.refused is None and d.config == {'risk': 0.1} and d.timeout == 0.1
    assert d.kind == 'stricter'
    assert 'risk 0.2 -> 0.1' in d.text and 'command_timeout 0.2 -> 0.1' in d.text
    # samples = 0: the count from risk, which the record says too.
    assert 'samples (from risk)' in d.text
    assert p.changes == [f'{d.text} (stricter, at 3.2 s)'] and p.integrity == {}


def test_looser_change_refused_unless_relaxation_allowed(config):
    d = policy().decide(config, 0.2, {'risk': 0.3}, None, 0.0)
    assert d.refused and "parameter 'risk'" in d.refused and 'stricter' in d.refused
    relaxed = policy(allow_relaxation=True)
    d = relaxed.decide(config, 0.2, {'risk': 0.3}, None, 0.0)
    assert d.refused is None and d.kind.startswith('LOOSER')
    assert 'relaxed' in relaxed.integrity and len(relaxed.changes) == 1


def test_passthrough_needs_its_flag_even_with_relaxation(config):
    d = policy(allow_relaxation=True).decide(config, 0.2, {'method': 'passthrough'}, None, 0.0)
    assert d.refused and 'allow_passthrough' in d.refused
    p = policy(allow_relaxation=True, allow_passthrough=True)
    assert p.decide(config, 0.2, {'method': 'passthrough'}, None, 0.0).refused is None
    assert 'passthrough' in p.integrity


def test_started_in_passthrough_is_noted():
    assert 'passthrough' in policy(method='passthrough').integrity


def test_invalid_batch_and_given_reason_refuse_everything(config):
    p = policy()
    assert p.decide(config, 0.2, {}, 'given reason', 0.0).refused == 'given reason'
    # An invalid configuration (the core's own check) names the parameter.
    d = p.decide(config, 0.2, {'kappa': -1.0}, None, 0.0)
    assert d.refused and d.refused.startswith('parameter ')
    assert p.changes == []


def test_no_change_is_taken_silently(config):
    p = policy()
    d = p.decide(config, 0.2, {'kappa': config.kappa}, None, 0.0)
    assert d.refused is None and d.text == '' and p.changes == []


def test_overrun_by_duration_and_by_lateness():
    m = OverrunMonitor(0.01)
    m.check(1.0, 1.005)
    assert m.text == '' and m.count == 0 and math.isnan(m.last_ms)
    m.check(1.01, 1.03)  # took 20 ms > 10 ms
    assert m.count == 1 and 'took 20.0 ms' in m.text and m.last_ms == pytest.approx(20.0)
    m.check(1.05, 1.051)  # started 40 ms after the last: > 2 periods
    assert m.count == 2 and 'started 40.0 ms after' in m.text
    m.check(1.06, 1.061)
    assert m.text == '' and m.count == 2
    m.resume()  # a pause is no overrun
    m.check(9.0, 9.001)
    assert m.text == '' and m.count == 2


def test_state_log_logs_changes_and_repeated_trouble_only():
    log = Logger()
    s = StateLog(Throttle(log, period=0.0))
    s.log('fast', 'ok')
    s.log('constructed', 'ok')  # both filtering: no change
    assert log.lines == ['state waiting -> fast: ok']
    s.log('invalid', 'bad input')  # the refusal logged it
    assert len(log.lines) == 1
    s.log('stale', 'joint state is 300 ms old')
    s.log('stale', 'joint state is 400 ms old')
    assert log.lines[1:] == ['state invalid -> stale: joint state is 300 ms old',
                             'state stale: joint state is 400 ms old']
    s.reset()
    s.log('fast', 'ok')
    assert log.lines[-1] == 'state waiting -> fast: ok'


def test_throttle_counts_what_it_left_out():
    log = Logger()
    t = Throttle(log, period=10.0)
    for k in range(3):
        t.warn(reason_kind(f'took {k}.5 ms'), f'took {k}.5 ms')
    assert log.lines == ['took 0.5 ms']
    t.period = 0.0
    t.warn('took # ms', 'again')
    assert log.lines[-1].startswith('again [repeated 2 more times')


def test_reason_kind_drops_numbers():
    assert reason_kind('1.5e-3 s and 20 ms') == '# s and # ms'


def test_policy_and_specs_import_no_ros():
    """The run-time policy, the parameter specs and the robot loading are
    importable (and so testable) without ROS."""
    import subprocess
    import sys
    code = ('import sys, cbf_filter.nodes.policy, cbf_filter.nodes.robot_config, '
            'cbf_filter.nodes.filter_params; '
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'rcl_interfaces', 'rosidl_runtime_py')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]', out
