"""config/gen3_filter.yaml applies to namespaced and renamed nodes.

Real processes read a copy of the shipped params file in which a few values
differ from the defaults (so that a value read back can only have come from
the file), and the test reads the values back through each node's
``get_parameters`` service:

- ``filter_node`` under ``__ns:=/arm1`` gets its own ``/**/filter_node``
  block and the shared ``/**`` block;
- ``filter_node`` renamed ``__node:=my_filter`` gets the shared block, not the
  ``/**/filter_node`` block, and a ``/**/my_filter`` block when there is one
  (the documented rule for renamed nodes);
- ``command_watchdog`` under the same namespace gets its own ``rate_hz``, not
  the filter's: the parameters whose name is shared but whose meaning is not
  stay in per-node blocks.
"""
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from rosproc import probe_node, query_service, rcl_params, start_node, stop_node

ROOT = Path(__file__).resolve().parent.parent
# Values that are not the defaults (checked below against the declarations).
FILTER_RATE, WATCHDOG_RATE, RENAMED_RATE, SEMANTIC_TIMEOUT = 50.0, 40.0, 25.0, 3.5
LIFECYCLE_KAPPA = 20.0  # in the /**/filter_lifecycle_node block only


@pytest.fixture(scope='module')
def params_file(tmp_path_factory) -> Path:
    """The shipped file with non-default values in three blocks, and a block
    for the renamed node."""
    data = yaml.safe_load((ROOT / 'config' / 'gen3_filter.yaml').read_text(encoding='utf-8'))
    data['/**']['ros__parameters']['semantic_timeout'] = SEMANTIC_TIMEOUT
    data['/**/filter_node']['ros__parameters']['rate_hz'] = FILTER_RATE
    data['/**/command_watchdog']['ros__parameters']['rate_hz'] = WATCHDOG_RATE
    data['/**/filter_lifecycle_node']['ros__parameters']['kappa'] = LIFECYCLE_KAPPA
    data['/**/my_filter'] = {'ros__parameters': {'rate_hz': RENAMED_RATE}}
    path = tmp_path_factory.mktemp('params') / 'gen3_filter.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope='module')
def probe():
    with probe_node('test_namespaces_probe') as p:
        yield p


def _get(probe, node_fqn: str, names: list[str], timeout: float = 30.0) -> dict:
    """The values of ``names`` on ``node_fqn``, read through its service."""
    node, ex = probe
    client = node.create_client(GetParameters, f'{node_fqn}/get_parameters')
    try:
        end = time.monotonic() + timeout
        while not client.service_is_ready():
            assert time.monotonic() < end, f'{node_fqn}/get_parameters never appeared'
            ex.spin_once(timeout_sec=0.05)

        def spin_until(pred, wall: float) -> bool:
            stop = time.monotonic() + wall
            while not pred() and time.monotonic() < stop:
                ex.spin_once(timeout_sec=0.05)
            return pred()

        res = query_service(client, GetParameters.Request(names=names), spin_until)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}
    finally:
        node.destroy_client(client)


def test_test_values_are_not_the_defaults():
    from cbf_filter.nodes import command_watchdog, filter_node
    f = {p.name: p.default for p in filter_node.PARAMS}
    w = {p.name: p.default for p in command_watchdog.PARAMS}
    assert FILTER_RATE != f['rate_hz'] and RENAMED_RATE != f['rate_hz']
    assert SEMANTIC_TIMEOUT != f['semantic_timeout'] and WATCHDOG_RATE != w['rate_hz']
    assert LIFECYCLE_KAPPA != f['kappa']


def _aggregator_filter_analyzer() -> dict:
    """The safety filter analyzer of config/diagnostics_aggregator.yaml."""
    data = yaml.safe_load((ROOT / 'config' / 'diagnostics_aggregator.yaml').read_text())
    return data['analyzers']['ros__parameters']['cbf_filter']['analyzers']['filter']


def test_namespaced_and_renamed_nodes_read_the_file(tmp_path, params_file, probe):
    args = ['--params-file', str(params_file)]
    names = set()
    sub = probe[0].create_subscription(DiagnosticArray, '/diagnostics',
                                       lambda m: names.update(s.name for s in m.status), 50)
    procs = {
        '/arm1/filter_node': start_node(tmp_path, 'filter_node', *args, '-r', '__ns:=/arm1',
                                        tag='_ns', gen3=False),
        '/my_filter': start_node(tmp_path, 'filter_node', *args, '-r', '__node:=my_filter',
                                 tag='_renamed', gen3=False),
        '/arm1/command_watchdog': start_node(tmp_path, 'command_watchdog', *args,
                                             '-r', '__ns:=/arm1', gen3=False),
    }
    try:
        ns = _get(probe, '/arm1/filter_node', ['rate_hz', 'semantic_timeout', 'urdf_path'])
        renamed = _get(probe, '/my_filter', ['rate_hz', 'semantic_timeout'])
        dog = _get(probe, '/arm1/command_watchdog', ['rate_hz'])
        want = {'/arm1/filter_node: safety filter', '/my_filter: safety filter'}
        end = time.monotonic() + 20.0
        while not want <= names and time.monotonic() < end:
            probe[1].spin_once(timeout_sec=0.05)
    finally:
        probe[0].destroy_subscription(sub)
        for p in procs.values():
            stop_node(p)
    logs = {k: p.log.read_text() for k, p in procs.items()}
    assert ns == {'rate_hz': FILTER_RATE, 'semantic_timeout': SEMANTIC_TIMEOUT,
                  'urdf_path': 'package://cbf_filter/urdf/gen3.urdf'}, logs['/arm1/filter_node']
    assert renamed == {'rate_hz': RENAMED_RATE, 'semantic_timeout': SEMANTIC_TIMEOUT}, \
        logs['/my_filter']
    assert dog == {'rate_hz': WATCHDOG_RATE}, logs['/arm1/command_watchdog']
    # Status names '<fully qualified node name>: safety filter', which the
    # aggregator example's 'contains' sorts under the filter in any namespace.
    assert want <= names, (names, logs)
    contains = _aggregator_filter_analyzer()['contains']
    assert all(any(c in n for c in contains) for n in want)


def test_renamed_node_without_its_block_keeps_the_defaults(tmp_path, params_file, probe):
    """The rule the docs state: /**/filter_node does not reach a renamed node."""
    p = start_node(tmp_path, 'filter_node', '--params-file', str(params_file),
                   '-r', '__node:=other_filter', gen3=False)
    try:
        got = _get(probe, '/other_filter', ['rate_hz', 'semantic_timeout'])
    finally:
        stop_node(p)
    assert got == {'rate_hz': 100.0, 'semantic_timeout': SEMANTIC_TIMEOUT}, p.log.read_text()


@pytest.mark.parametrize('namespace', ['/', '/arm1', '/a/b'])
def test_every_node_gets_the_shared_block_and_its_own(namespace):
    """As rcl parses the shipped file: each node of the package, in any
    namespace, gets exactly the /** block overlaid with its /**/<node> block."""
    from cbf_filter.nodes import reference
    path = ROOT / 'config' / 'gen3_filter.yaml'
    data = yaml.safe_load(path.read_text(encoding='utf-8'))
    for node in reference.NODES:
        want = dict(data['/**']['ros__parameters'], **data[f'/**/{node}']['ros__parameters'])
        got = {k: v for k, (_, v) in rcl_params(path, node, namespace).items()}
        assert got == want, node


def test_lifecycle_node_reads_its_block(tmp_path, params_file, probe):
    """A real filter_lifecycle_node (unconfigured: its parameters are declared
    at start) takes its own block's value and the shared block."""
    p = start_node(tmp_path, 'filter_lifecycle_node', '--params-file', str(params_file),
                   '-r', '__ns:=/arm2', gen3=False)
    try:
        got = _get(probe, '/arm2/filter_lifecycle_node', ['kappa', 'rate_hz', 'semantic_timeout'])
    finally:
        stop_node(p)
    assert got == {'kappa': LIFECYCLE_KAPPA, 'rate_hz': 100.0,
                   'semantic_timeout': SEMANTIC_TIMEOUT}, p.log.read_text()


def test_command_line_overrides_the_file(tmp_path, params_file, probe):
    """`--params-file gen3_filter.yaml -p rate_hz:=...` (the README's wiring):
    the command line wins over the file's /**/filter_node block. rcl merges a
    -p into the file's /** block, and rclpy applies the matching blocks in
    their order in the file, so the file keeps /** last."""
    p = start_node(tmp_path, 'filter_node', '--params-file', str(params_file),
                   '-p', 'rate_hz:=77.0', '-r', '__ns:=/cli', tag='_cli', gen3=False)
    try:
        got = _get(probe, '/cli/filter_node', ['rate_hz', 'semantic_timeout'])
    finally:
        stop_node(p)
    assert got == {'rate_hz': 77.0, 'semantic_timeout': SEMANTIC_TIMEOUT}, p.log.read_text()
