"""cbf-filter tune: the choice rule, the params file it writes and that a
real filter_node process takes that file (its parameter declarations)."""

import os

import numpy as np
import pytest
import yaml

from arms import cmeel_prefix
from cbf_filter.nodes.filter_node import PARAMS
from cbf_filter.tools.sweep import main_tune
from cbf_filter.tools.sweep.tune import check_params
from freshproc import in_fresh_process
from rosproc import start_node, stop_node
from test_nodes import Probe, ros  # noqa: F401 (ros: the probe node fixture)

UR5_JOINTS = ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
              'wrist_2_joint', 'wrist_3_joint']
START = 60.0  # s: a process start under a loaded machine, not a timing claim


@pytest.fixture(scope='module')
def tuned(tmp_path_factory):
    """A small tune on the UR5 block scene (0.3 s trials: nothing reaches the
    goal, so the rule decides on collisions, the budget and tick p99)."""
    d = tmp_path_factory.mktemp('tune')
    spec = d / 'spec.yaml'
    spec.write_text(yaml.safe_dump({
        'name': 'tune_ur5', 'scenes': ['ur5_block'], 'seeds': [0, 1],
        'methods': ['sampled_cbf', 'linearized_sdf', 'passthrough'],
        'trial': {'time_limit': 0.3}, 'grid': {'kappa': [50.0, 100.0]}}))
    out = d / 'ur5_filter.yaml'
    # the dedicated rerun runs in the tuning process and must reproduce the
    # workers' results exactly: a fresh process, whatever ran before (freshproc)
    rc = in_fresh_process(main_tune, [str(spec), '--out', str(out), '--workers', '2',
                                      '--budget-ms', '1000', '--no-progress'])
    return rc, spec, out


def test_tune_writes_a_params_file_of_node_parameters(tuned):
    rc, _spec, out = tuned
    assert rc == 0
    doc = yaml.safe_load(out.read_text())
    params = doc['/**']['ros__parameters']
    names = {p.name for p in PARAMS}
    assert set(params) <= names and params['method'] in ('sampled_cbf', 'linearized_sdf')
    assert params['kappa'] in (50.0, 100.0) and isinstance(params['kappa'], float)
    assert params['joints'] == UR5_JOINTS and params['urdf_path'].endswith('ur5_robot.urdf')
    check_params(params)
    md = out.with_suffix('.md').read_text()
    assert '**chosen**' in md
    assert 'passthrough does not filter' in md or 'collision(s)' in md  # never chosen
    assert 'tick times taken under load' in md  # two workers
    # the budget was judged on a dedicated rerun, which reproduced the outcomes
    assert 'judged on a dedicated rerun' in md
    chosen = [ln for ln in md.splitlines() if '**chosen**' in ln][0].split('|')
    assert float(chosen[6]) > 0  # its dedicated tick p99 (ms)
    assert '# filter_node parameters chosen by' in out.read_text()
    assert out.with_suffix('.png').stat().st_size > 0


def test_tune_without_a_qualifying_set_writes_no_params(tuned, tmp_path):
    _rc, spec, _out = tuned
    out = tmp_path / 'none.yaml'
    out.write_text('# an earlier choice\n')  # must not survive a run that rejects every set
    # the same trials (resumed from their results file) against a budget nothing meets
    (tmp_path / 'none.jsonl').write_text(_out.with_suffix('.jsonl').read_text())
    assert in_fresh_process(main_tune, [str(spec), '--out', str(out), '--workers', '1',
                                        '--budget-ms', '0.001', '--timing-trials', '1',
                                        '--no-progress']) == 1
    assert not out.exists() and 'tick p99' in out.with_suffix('.md').read_text()


@pytest.mark.parametrize('params, what', [
    ({'kapa': 1.0}, "'kapa' is not a filter_node parameter"),
    ({'kappa': 100}, "'kappa' must be float"),
    ({'risk': 1.0}, "'risk' = 1.0 is outside"),
    ({'method': 'fast'}, "'method' must be one of"),
    ({'joints': [1, 2]}, "'joints' must be a list of str"),
])
def test_check_params_refuses_what_the_node_would(params, what):
    with pytest.raises(ValueError, match=what):
        check_params(params)


def test_filter_node_starts_with_the_tuned_file(ros, tuned, tmp_path):  # noqa: F811
    """A real filter_node given the file (plus its cell) loads the UR5 and filters."""
    _rc, _spec, out = tuned
    probe = Probe(*ros, ns='/tu')
    probe.q = probe.joint_state([-0.9, -1.3, 1.6, -1.9, -1.57, 0.0], UR5_JOINTS)
    probe.u = np.zeros(6)
    prefix = os.pathsep.join(filter(None, [str(cmeel_prefix()),
                                           os.environ.get('AMENT_PREFIX_PATH')]))
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/tu', '--params-file', str(out),
                   '-p', 'scene_file:=ur5_block', gen3=False, env={'AMENT_PREFIX_PATH': prefix})
    try:
        assert probe.wait(lambda: probe.cmds or p.poll() is not None, START), p.log.read_text()
        assert probe.wait_cmd(lambda c: c.shape == (6,) and np.all(c == 0.0), 5.0)
    finally:
        assert stop_node(p) == 0
    log = p.log.read_text()
    assert "robot 'ur5'" in log and 'Traceback' not in log, log


def _row(method, kappa, seed, success, collided, tick_ms):
    key = {'scene': 'ur5_block', 'method': method, 'params': {'kappa': kappa},
           'robot': {'urdf': None}, 'seed': seed}
    return {'id': f'{method}{kappa}{seed}', 'key': key, 'ticks_ms': [tick_ms] * 10,
            'under_load': True,
            'result': {'success': success, 'collided': collided, 'min_clearance_m': 0.001}}


def test_choice_rule_collisions_first_then_successes_then_budget():
    from cbf_filter.tools.sweep.tune import candidates, choose
    rows = [_row('sampled_cbf', 50.0, s, True, s == 1, 1.0) for s in range(3)]  # a collision
    rows += [_row('sampled_cbf', 100.0, s, s < 2, False, 20.0) for s in range(3)]  # 2/3, slow
    rows += [_row('linearized_sdf', 50.0, s, s < 1, False, 2.0) for s in range(3)]  # 1/3, fast
    rows += [_row('passthrough', 50.0, s, True, False, 0.1) for s in range(3)]  # never
    cands = candidates(rows)
    by = {(c.method, c.params): c for c in cands}
    assert by[('sampled_cbf', 'kappa=50')].unsafe(1) == '1 collision(s)'
    assert by[('passthrough', 'kappa=50')].unsafe(1) == 'passthrough does not filter'
    best = choose(cands, 1, budget_ms=50.0)
    assert (best.method, best.params, best.successes) == ('sampled_cbf', 'kappa=100', 2)
    best = choose(cands, 1, budget_ms=10.0)  # the slow set is out: the fast one
    assert (best.method, best.successes) == ('linearized_sdf', 1)
    assert choose(cands, 1, budget_ms=1.0) is None
    assert choose(cands, 2, budget_ms=50.0) is None  # a scene not run
