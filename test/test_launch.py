"""launch/filter.launch.py, without the launch packages.

``launch`` and ``launch_ros`` are not on the package index the project installs
from (only an unrelated ``launch`` 0.1.3 of 2017 is), so ``ros2 launch`` cannot
run here. What can be checked without them:

- the file parses, and imports without them (they are imported inside
  ``generate_launch_description``);
- every executable it starts is a console script of setup.py, under the name
  the node gives itself (so config/gen3_filter.yaml's ``/**/<node>`` keys
  reach it);
- every parameter it overrides is declared by that node, with the type;
- every remap names a topic that node creates;
- the layout it builds is wired: started as the processes launch_ros would
  start (``--ros-args -r __node:= -r __ns:= --params-file -p -r``), in a
  namespace, the watchdog forwards the filter's command to the remapped
  controller topic;
- no combination of arguments feeds a velocity controller from the filter
  without the watchdog in between.

That it is installed into share/cbf_filter/launch is checked by the colcon
build in test/test_packaging_colcon.py.
"""
import ast
import importlib.util
import os
import re
import sys
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from rosproc import probe_node, rcl_params, stop_node

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / 'launch' / 'filter.launch.py'


@pytest.fixture(scope='module')
def launch_file():
    """The launch file as a module (it must not need launch to import)."""
    spec = importlib.util.spec_from_file_location('filter_launch', LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    before = set(sys.modules)
    spec.loader.exec_module(mod)
    assert not {m for m in set(sys.modules) - before if m.split('.')[0] in
                ('launch', 'launch_ros')}, 'imports launch at module level'
    return mod


def _console_scripts() -> dict[str, str]:
    """setup.py's console scripts: name -> module."""
    tree = ast.parse((ROOT / 'setup.py').read_text(encoding='utf-8'))
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = re.fullmatch(r'\s*([\w-]+)\s*=\s*([\w.]+):main\s*', node.value)
            if m:
                out[m.group(1)] = m.group(2)
    return out


def _module_source(executable: str) -> str:
    module = _console_scripts()[executable]
    return (ROOT / Path(*module.split('.'))).with_suffix('.py').read_text(encoding='utf-8')


def _node_name(executable: str) -> str:
    """The name in the node's ``super().__init__('<name>', ...)``."""
    for node in ast.walk(ast.parse(_module_source(executable))):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == '__init__' and node.args
                and isinstance(node.args[0], ast.Constant)):
            return node.args[0].value
    raise AssertionError(f'{executable}: no super().__init__(name)')


def _topics(executable: str) -> set[str]:
    """The topic names a node module creates publishers and subscriptions
    on (create_publisher/create_subscription, ZeroOnExit: the 2nd argument)."""
    out = set()
    for node in ast.walk(ast.parse(_module_source(executable))):
        if isinstance(node, ast.Call):
            name = getattr(node.func, 'attr', getattr(node.func, 'id', ''))
            if name in ('create_publisher', 'create_subscription', 'ZeroOnExit') \
                    and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant):
                out.add(node.args[1].value)
    return out


def _all_specs(mod) -> list[dict]:
    """The node specs of both routes, with every override set."""
    values = {'scene_file': 'window', 'watchdog_timeout': '0.05', 'watchdog_joint_count': '7'}
    return [s for route in mod.ROUTES for s in mod.node_specs(dict(values, route=route), '/share')]


def test_parses_and_declares_every_argument_it_reads(launch_file):
    tree = ast.parse(LAUNCH.read_text(encoding='utf-8'))
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    used = set(launch_file.FILTER_REMAPS.values()) | set(launch_file.TRAJECTORY_REMAPS.values()) \
        | set(launch_file.WATCHDOG_REMAPS.values()) \
        | {a for a, _ in launch_file.FILTER_OVERRIDES.values()} \
        | {a for a, _ in launch_file.WATCHDOG_OVERRIDES.values()}
    assert used <= set(launch_file.ARGUMENTS)


def test_executables_are_console_scripts_under_their_own_names(launch_file):
    scripts = _console_scripts()
    for spec in _all_specs(launch_file):
        assert spec['executable'] in scripts, spec['executable']
        assert spec['name'] == _node_name(spec['executable'])


def test_overrides_are_declared_parameters_of_their_type(launch_file):
    from cbf_filter.nodes import reference
    for spec in _all_specs(launch_file):
        declared = {p.name: p for p in reference.node_params(spec['executable'])}
        overrides = [p for p in spec['parameters'] if isinstance(p, dict)]
        assert overrides, spec['executable']
        for name, value in overrides[0].items():
            assert name in declared, (spec['executable'], name)
            assert type(value) is type(declared[name].default), (name, value)


def _remap_cases():
    spec = importlib.util.spec_from_file_location('filter_launch_cases', LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    cases = [('filter_node', t) for t in {**mod.FILTER_REMAPS, **mod.TRAJECTORY_REMAPS}]
    return cases + [('command_watchdog', t) for t in mod.WATCHDOG_REMAPS]


@pytest.mark.parametrize('executable, topic', _remap_cases())
def test_remaps_name_topics_the_node_uses(executable, topic):
    assert topic in _topics(executable), sorted(_topics(executable))


def test_layouts(launch_file):
    with_dog = launch_file.node_specs({'namespace': 'arm1', 'route': 'velocity',
                                       'velocity_command': '/arm1/vc/commands',
                                       'nominal_command': '/servo_node/commands'}, '/share')
    assert [s['executable'] for s in with_dog] == ['filter_node', 'command_watchdog']
    assert all(s['namespace'] == 'arm1' for s in with_dog)
    assert with_dog[0]['parameters'] == ['/share/config/gen3_filter.yaml']
    assert ('~/nominal_command', '/servo_node/commands') in with_dog[0]['remappings']
    assert not any(src == '~/filtered_command' for src, _ in with_dog[0]['remappings'])
    assert with_dog[1]['remappings'] == [('forward_velocity_controller/commands',
                                          '/arm1/vc/commands')]
    default = launch_file.node_specs({'params_file': 'my.yaml',
                                      'velocity_command': 'vc/commands'}, '/share')
    assert [s['executable'] for s in default] == ['filter_node']  # route:=trajectory
    assert default[0]['parameters'] == ['my.yaml']
    assert ('~/filtered_trajectory', 'joint_trajectory_controller/joint_trajectory') \
        in default[0]['remappings']
    assert not any(src == '~/filtered_command' for src, _ in default[0]['remappings'])


def test_no_arguments_feed_a_velocity_controller_without_the_watchdog(launch_file):
    """Every route, lifecycle, namespace and topic choice: the filter's
    Float64MultiArray output is never remapped (only the watchdog reads it),
    and whatever reaches velocity_command comes from the watchdog."""
    import itertools
    seen = 0
    for route, lc, ns, vc, tc in itertools.product(
            launch_file.ROUTES, ('true', 'false'), ('', 'arm1'),
            ('forward_velocity_controller/commands', '/arm1/vc/commands', 'my/commands'),
            ('joint_trajectory_controller/joint_trajectory', '/vc/commands', '')):
        specs = launch_file.node_specs({'route': route, 'lifecycle': lc, 'namespace': ns,
                                        'velocity_command': vc, 'trajectory_command': tc},
                                       '/share')
        for spec in specs:
            for src, dst in spec['remappings']:
                if spec['executable'] != 'command_watchdog':
                    assert src != '~/filtered_command' and not src.endswith('filtered_command'), \
                        (route, lc, spec)
                    assert dst != vc or src == '~/filtered_trajectory', (route, spec)
                seen += 1
        assert (route == 'velocity') == any(s['executable'] == 'command_watchdog' for s in specs)
    assert seen > 0


def test_lifecycle_layout(launch_file):
    """lifecycle:=true: the managed node in place of filter_node, the same remaps
    (its topics are filter_node's: both are FilterBase), the watchdog fed from it."""
    from cbf_filter.nodes.filter_lifecycle_node import LifecycleFilterNode
    from cbf_filter.nodes.filter_node import FilterBase
    args = {'lifecycle': 'true', 'route': 'velocity', 'nominal_command': '/servo_node/commands'}
    managed, plain = (launch_file.node_specs(dict(args, lifecycle=v), '/share')
                      for v in ('true', 'false'))
    assert [s['executable'] for s in managed] == ['filter_lifecycle_node', 'command_watchdog']
    assert managed[0]['name'] == _node_name('filter_lifecycle_node')
    assert managed[0]['executable'] in _console_scripts()
    assert managed[0]['remappings'] == plain[0]['remappings']
    assert issubclass(LifecycleFilterNode, FilterBase)
    assert {src for src, _ in managed[0]['remappings']} <= _topics('filter_node')
    assert (launch_file.WATCHDOG_INPUT, 'filter_lifecycle_node/filtered_command') \
        in managed[1]['remappings']
    assert launch_file.WATCHDOG_INPUT in _topics('command_watchdog')
    assert not any(src == launch_file.WATCHDOG_INPUT for src, _ in plain[1]['remappings'])
    alone = launch_file.node_specs(dict(args, route='trajectory'), '/share')
    assert [s['executable'] for s in alone] == ['filter_lifecycle_node']


@pytest.mark.parametrize('namespace', ['', 'arm1'])
def test_the_launched_lifecycle_node_gets_the_filter_node_values(launch_file, namespace):
    """lifecycle:=true starts filter_lifecycle_node under its own name with the
    shipped file: as rcl parses that file, it gets what filter_node gets
    (test_namespaces.py reads the values back from a running one)."""
    spec = launch_file.node_specs({'lifecycle': 'true', 'namespace': namespace}, str(ROOT))[0]
    path = ROOT / 'config' / 'gen3_filter.yaml'
    assert spec['parameters'] == [str(path)]
    ns = '/' + namespace
    assert rcl_params(path, spec['name'], ns) == rcl_params(path, 'filter_node', ns)


@pytest.mark.parametrize('args, match', [
    ({'use_watchdog': 'false'}, 'use_watchdog: removed'),
    ({'use_watchdog': 'true'}, 'route:=velocity'),
    ({'route': 'direct'}, 'route'),
    ({'lifecycle': 'yes'}, 'lifecycle'),
    ({'route': 'velocity', 'watchdog_timeout': 'fast'}, 'watchdog_timeout'),
    ({'nominal': 'x'}, 'unknown'),
])
def test_bad_arguments_are_one_line_errors(launch_file, args, match):
    with pytest.raises(ValueError, match=match):
        launch_file.node_specs(args, '/share')


# ------------------------------------------------------------------ wired, for real
def ros_args(spec: dict, tmp_path: Path) -> list[str]:
    """The command line launch_ros gives a Node action of these arguments."""
    out = ['--ros-args', '-r', f"__node:={spec['name']}"]
    if spec['namespace']:
        out += ['-r', f"__ns:=/{spec['namespace'].strip('/')}"]
    for i, p in enumerate(spec['parameters']):
        if isinstance(p, dict):
            f = tmp_path / f"{spec['name']}_{i}.yaml"
            f.write_text(yaml.safe_dump({'/**': {'ros__parameters': p}}))
            p = f
        out += ['--params-file', str(p)]
    for src, dst in spec['remappings']:
        out += ['-r', f'{src}:={dst}']
    return out


def test_layout_is_wired_in_a_namespace(launch_file, tmp_path):
    specs = launch_file.node_specs({'namespace': 'arm1', 'route': 'velocity',
                                    'velocity_command': 'vc/commands',
                                    'watchdog_joint_count': '7'}, str(ROOT))
    procs = []
    for spec in specs:
        log = open(tmp_path / f"{spec['name']}.log", 'w')  # noqa: SIM115
        p = subprocess.Popen([sys.executable, '-m', _console_scripts()[spec['executable']],
                              *ros_args(spec, tmp_path)], stdin=subprocess.DEVNULL,
                             stdout=log, stderr=subprocess.STDOUT,
                             env=dict(os.environ, PYTHONUNBUFFERED='1'))
        p.log, p.fh = tmp_path / f"{spec['name']}.log", log
        procs.append(p)
    got = []
    try:
        with probe_node('test_launch_probe') as (node, ex):
            pub_q = node.create_publisher(JointState, '/arm1/joint_states', 10)
            pub_u = node.create_publisher(Float64MultiArray, '/arm1/filter_node/nominal_command',
                                          10)
            node.create_subscription(Float64MultiArray, '/arm1/vc/commands',
                                     lambda m: got.append(np.array(m.data)), 10)
            names = [f'joint_{i}' for i in range(1, 8)]
            u = [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
            end = time.monotonic() + 40.0
            while time.monotonic() < end and not any(np.any(c != 0.0) for c in got):
                pub_q.publish(JointState(name=names, position=[0.0, 0.3, 0.0, 1.5, 0.0, 0.5,
                                                               0.0]))
                pub_u.publish(Float64MultiArray(data=u))
                ex.spin_once(timeout_sec=0.01)
    finally:
        for p in procs:
            stop_node(p)
    logs = '\n'.join(p.log.read_text() for p in procs)
    moving = [c for c in got if np.any(c != 0.0)]
    assert moving, f'nothing but zeros on /arm1/vc/commands ({len(got)} messages):\n{logs}'
    assert all(c.size == 7 for c in got)
    assert np.allclose(moving[-1], u, atol=1e-9), moving[-1]  # far from anything: unchanged
