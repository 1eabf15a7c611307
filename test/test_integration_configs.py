"""The integration examples in config/ use the parameters their packages declare.

config/servo_example.yaml (MoveIt Servo), config/controllers_example.yaml
(ros2_control) and config/diagnostics_aggregator.yaml are read by rcl itself
(``--params-file`` on a node of the name each block is for, all overrides
declared), so the names and types checked are the ones those nodes would see.
They are checked against the declarations written down from the packages'
Jazzy sources in test/upstream_params.py (with the commits), including the
start-up checks that make Servo exit and joint_trajectory_controller refuse
its interfaces.
"""
import re
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml

import upstream_params as up
from rosproc import rcl_params

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config'
def _spec(table: dict, name: str, tokens: dict[str, str]):
    """The entry of ``table`` for ``name``; placeholders match ``tokens``'
    patterns (``<joint>``: one of the joints, ``<controller>``: any name)."""
    if name in table:
        return table[name]
    for key, spec in table.items():
        pattern = re.escape(key)
        for ph, rx in tokens.items():
            pattern = pattern.replace(re.escape(ph), rx)
        if re.fullmatch(pattern, name):
            return spec
    return None


def _rule_error(name: str, kind: str, rule, value) -> str | None:
    if rule is None:
        return None
    values = list(value) if kind.endswith('_array') else [value]
    if isinstance(rule[0], str) and rule[0] in ('>', '>=', '[]'):
        op = rule[0]
        ok = all((v > rule[1]) if op == '>' else (v >= rule[1]) if op == '>=' else
                 (rule[1] <= v <= rule[2]) for v in values)
        return None if ok else f'{name}: {value!r} breaks {rule}'
    bad = [v for v in values if v not in rule]
    return f'{name}: {bad} not among {rule}' if bad else None


def check_against(params: dict, table: dict, prefix: str = '', tokens=None) -> list[str]:
    """Every parameter under ``prefix`` is in ``table`` with its type and rule."""
    errors = []
    for full, (kind, value) in params.items():
        if not full.startswith(prefix):
            errors.append(f'{full}: outside {prefix!r}')
            continue
        name = full[len(prefix):]
        spec = _spec(table, name, tokens or {})
        if spec is None:
            errors.append(f'{full}: not a parameter of the package')
            continue
        if kind != spec[0]:
            errors.append(f'{full}: {kind}, declared {spec[0]}')
            continue
        errors.extend(e for e in [_rule_error(full, kind, spec[1], value)] if e)
    return errors


def test_checker_catches_wrong_names_types_and_choices():
    params = {'moveit_servo.publish_period': ('int', 1),
              'moveit_servo.command_out_type': ('string', 'std_msgs/Float32MultiArray'),
              'moveit_servo.publish_joint_velocity': ('bool', True),
              'moveit_servo.override_velocity_scaling_factor': ('double', 1.5)}
    errors = check_against(params, up.SERVO, 'moveit_servo.')
    assert len(errors) == 4, errors


def _filter_joints() -> list[str]:
    data = yaml.safe_load((CONFIG / 'gen3_filter.yaml').read_text(encoding='utf-8'))
    return data['/**']['ros__parameters']['joints']


# ------------------------------------------------------------------ MoveIt Servo
SERVO_BLOCKS = {'servo_node': ('std_msgs/Float64MultiArray', '~/nominal_command'),
                'servo_node_trajectory': ('trajectory_msgs/JointTrajectory',
                                          '~/nominal_trajectory')}


@pytest.mark.parametrize('node', SERVO_BLOCKS)
def test_servo_example_names_types_and_checks(node):
    params = rcl_params(CONFIG / 'servo_example.yaml', node)
    assert params, f'no parameters for {node}'
    assert check_against(params, up.SERVO, up.SERVO_PREFIX + '.') == []
    values = {k[len(up.SERVO_PREFIX) + 1:]: v for k, (_, v) in params.items()}
    assert up.servo_refusals(values) == []
    out_type, _ = SERVO_BLOCKS[node]
    assert values['command_out_type'] == out_type
    assert values['publish_joint_velocities'] is True  # the filter takes velocities


@pytest.mark.parametrize('namespace', ['/', '/arm1'])
@pytest.mark.parametrize('node', SERVO_BLOCKS)
def test_servo_publishes_where_the_filter_listens(node, namespace):
    """Servo's command_out_topic and joint_topic, resolved in its namespace,
    are the filter's nominal input and joint_states in the same namespace."""
    params = rcl_params(CONFIG / 'servo_example.yaml', node)
    out_topic = params['moveit_servo.command_out_topic'][1]
    joint_topic = params['moveit_servo.joint_topic'][1]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        servo = rclpy.create_node(node, namespace=namespace, context=ctx)
        filt = rclpy.create_node('filter_node', namespace=namespace, context=ctx)
        assert servo.resolve_topic_name(out_topic) == \
            filt.resolve_topic_name(SERVO_BLOCKS[node][1])
        assert servo.resolve_topic_name(joint_topic) == filt.resolve_topic_name('joint_states')
    finally:
        rclpy.shutdown(context=ctx)


def test_servo_refuses_the_old_readme_settings():
    """command_out_type Float64MultiArray with publish_joint_velocities true and
    publish_joint_positions left at its default (true): Servo exits."""
    old = {'command_out_type': 'std_msgs/Float64MultiArray', 'publish_joint_velocities': True}
    assert any('both true' in r for r in up.servo_refusals(old))
    assert up.servo_refusals(dict(old, publish_joint_positions=False)) == []


def test_servo_example_collision_settings_are_servos_defaults():
    """The thresholds the docs quote (10 Hz, 0.02 m scene, 0.01 m self)."""
    params = rcl_params(CONFIG / 'servo_example.yaml', 'servo_node')
    for key in ('collision_check_rate', 'scene_collision_proximity_threshold',
                'self_collision_proximity_threshold'):
        assert params[f'moveit_servo.{key}'][1] == up.SERVO_DEFAULTS[key]


# ------------------------------------------------------------------ ros2_control
def test_controller_manager_block():
    params = rcl_params(CONFIG / 'controllers_example.yaml', 'controller_manager')
    assert check_against(params, up.CONTROLLER_MANAGER, tokens={'<controller>': r'\w+'}) == []
    types = {k.split('.')[0]: v for k, (_, v) in params.items() if k.endswith('.type')}
    assert set(types.values()) <= set(up.CONTROLLER_TYPES)
    assert types['forward_velocity_controller'] == \
        'velocity_controllers/JointGroupVelocityController'
    assert types['joint_trajectory_controller'] == \
        'joint_trajectory_controller/JointTrajectoryController'


@pytest.mark.parametrize('namespace', ['/', '/arm1'])
def test_forward_velocity_controller_block(namespace):
    params = rcl_params(CONFIG / 'controllers_example.yaml', 'forward_velocity_controller',
                        namespace)
    assert check_against(params, up.FORWARD_COMMAND) == []
    # data[i] of the filter's command goes to joints[i]: the same order.
    assert params['joints'][1] == _filter_joints()
    assert 'interface_name' not in params  # JointGroupVelocityController sets it itself


def test_joint_trajectory_controller_block():
    params = rcl_params(CONFIG / 'controllers_example.yaml', 'joint_trajectory_controller')
    joints = params['joints'][1]
    tokens = {'<joint>': '(' + '|'.join(map(re.escape, joints)) + ')'}
    assert check_against(params, up.JOINT_TRAJECTORY, tokens=tokens) == []
    assert set(joints) == set(_filter_joints())
    command, state = params['command_interfaces'][1], params['state_interfaces'][1]
    assert command == ['velocity'] and up.jtc_interface_refusals(command, state) == []
    # Velocity alone runs the PID adapter: ff 1 and no gains pass the filter's velocity.
    for j in joints:
        assert params[f'gains.{j}.ff_velocity_scale'][1] == 1.0
        assert all(params[f'gains.{j}.{g}'][1] == 0.0 for g in 'pid')


def test_filter_trajectories_end_at_rest():
    """allow_nonzero_velocity_at_trajectory_end false accepts what the filter
    sends: its trajectories end at zero velocity."""
    from cbf_filter.core.filter.command import ValidityProfile
    from cbf_filter.nodes.command_msgs import trajectory_command
    names = _filter_joints()
    msg = trajectory_command(names, np.zeros(len(names)), np.full(len(names), 0.3), 0,
                             ValidityProfile(horizon=0.05, period=0.01))
    assert msg.joint_names == names
    assert np.all(np.abs(msg.points[-1].velocities) <= np.finfo(np.float32).eps)


def test_jtc_interface_rules_catch_a_bad_combination():
    assert up.jtc_interface_refusals(['velocity', 'effort'], ['position'])
    assert up.jtc_interface_refusals(['velocity'], ['velocity'])


# ------------------------------------------------------------------ diagnostics
def _analyzers(params: dict) -> dict[str, dict]:
    """The analyzers of the aggregator's tree by their dotted path."""
    tree = {}
    for k, (kind, v) in params.items():
        if k.startswith('analyzers.'):
            head, _, key = k.rpartition('.')
            tree.setdefault(head, {})[key] = (kind, v)
    return tree


def generic_match(analyzer: dict, name: str) -> bool:
    """GenericAnalyzer::match (src/generic_analyzer.cpp): regex (whole name),
    startswith, contains."""
    get = lambda key: analyzer.get(key, ('', []))[1]  # noqa: E731
    return (any(re.fullmatch(rx, name) for rx in get('regex'))
            or any(name.startswith(s) for s in get('startswith'))
            or any(s in name for s in get('contains')))


def test_aggregator_example_keys():
    params = rcl_params(CONFIG / 'diagnostics_aggregator.yaml', up.AGGREGATOR_NODE)
    top = {k: v for k, v in params.items() if not k.startswith('cbf_filter.')}
    assert check_against(top, up.AGGREGATOR) == []
    tree = _analyzers({k.removeprefix('cbf_filter.'): v for k, v in params.items()
                       if k.startswith('cbf_filter.analyzers.')})
    group = {k.removeprefix('cbf_filter.'): v for k, v in params.items()
             if k.startswith('cbf_filter.') and k.count('.') == 1}
    assert group['type'][1] == 'diagnostic_aggregator/AnalyzerGroup'
    assert check_against(group, up.ANALYZER_GROUP) == []
    assert set(tree) == {'analyzers.filter', 'analyzers.watchdog'}
    for path, analyzer in tree.items():
        assert {'type', 'path'} <= set(analyzer), path  # both needed to load it
        assert analyzer['type'][1] in up.ANALYZER_TYPES
        assert check_against(analyzer, up.GENERIC_ANALYZER) == [], path


@pytest.mark.parametrize('name, which', [
    ('/filter_node: safety filter', 'filter'),
    ('/arm1/filter_node: safety filter', 'filter'),
    ('/my_filter: safety filter', 'filter'),
    ('/command_watchdog: command watchdog', 'watchdog'),
    ('/arm1/command_watchdog: command watchdog', 'watchdog'),
    ('/arm1/controller_manager: controllers', None),
])
def test_aggregator_example_sorts_the_status_names(name, which):
    params = rcl_params(CONFIG / 'diagnostics_aggregator.yaml', up.AGGREGATOR_NODE)
    tree = _analyzers({k.removeprefix('cbf_filter.'): v for k, v in params.items()
                       if k.startswith('cbf_filter.analyzers.')})
    matched = {path.rpartition('.')[2] for path, a in tree.items() if generic_match(a, name)}
    assert matched == ({which} if which else set())
