"""config/gen3_filter.yaml, generated from the nodes' parameter tables.

Every parameter every node declares (``PARAMS`` of each node in
:data:`NODES`) appears in the file with its description, unit, range
and default; the Kinova Gen3's own values (:data:`GEN3_VALUES`) replace the
defaults where the Gen3 needs them. The robot parameters (``robot_params`` and
``limit_params``, the same meaning in every node) go into the ``/**`` block, which stays last so
that a ``-p`` on the command line (which joins ``/**``) wins; every other
parameter goes into its node's ``/**/<node>`` block.

``python -m cbf_filter.nodes.reference --write config/gen3_filter.yaml``
rewrites the file, ``--check`` exits 1 when it differs from the code
(test/test_docs.py runs the check).
"""
from __future__ import annotations

import json
from typing import Any, Sequence

from cbf_filter.nodes.catalog import NODES, node_params
from cbf_filter.nodes.robot_config import limit_params, robot_params

GEN3_JOINTS = [f'joint_{i}' for i in range(1, 8)]

#: The Gen3's values where they differ from the declared defaults: block -> name -> value.
GEN3_VALUES: dict[str, dict[str, Any]] = {
    '/**': {'joints': GEN3_JOINTS, 'urdf_path': 'package://cbf_filter/urdf/gen3.urdf',
            'joint_limits_file': 'package://cbf_filter/config/gen3_joint_limits.yaml',
            'controller_rate_hz': 100.0},  # config/controllers_example.yaml's update_rate
    'waypoint_follower': {'scene_file': 'window'},
    'command_watchdog': {'joint_count': 7},
}

#: What a user changes for another arm: (block, parameter, why), listed at the top.
SET_FOR_YOUR_ARM: tuple[tuple[str, str, str], ...] = (
    ('/**', 'joints', "the velocity controller's joint order"),
    ('/**', 'urdf_path', 'your URDF (or robot_description; both empty: the '
     '/robot_description topic)'),
    ('/**', 'srdf_path', 'your SRDF, if it is not beside the URDF or on '
     '/robot_description_semantic'),
    ('/**', 'joint_limits_file', "your MoveIt config's joint_limits.yaml (the joints' "
     'acceleration limits; or acceleration_limits)'),
    ('/**', 'controller_rate_hz', "your controller manager's update_rate"),
    ('filter_node', 'scene_file', 'the static obstacles of your cell (docs/scenes.md)'),
    ('filter_node', 'cloud_topic', "a depth camera's PointCloud2, with camera_position and "
     'camera_quaternion (docs/perception.md)'),
    ('command_watchdog', 'joint_count', 'your number of joints (route:=velocity)'),
)

HEADER = """\
# cbf_filter node parameters for the Kinova Gen3: every parameter of every node, with its
# description, [unit] and range; the Gen3's values where it needs its own, else the defaults.
# Generated from the code: python -m cbf_filter.nodes.reference --write config/gen3_filter.yaml
# Use: ros2 run cbf_filter filter_node --ros-args --params-file config/gen3_filter.yaml
#
# For your arm, copy this file and set:
{arm}
#
# "runtime" parameters may be changed with `ros2 param set`, to stricter values only unless
# allow_runtime_relaxation is true; the others are read-only once the node runs. Doubles need
# a decimal point (1.0, not 1): ROS parameters are typed.
#
# Keys apply under any namespace (docs/integration.md#namespaces): /**/<node> is that node
# name in any namespace; /** (last, so that -p on the command line wins) reaches every node
# and holds only the robot parameters (the robot, its acceleration limits, its controller's
# rate), which mean the same in every node. A renamed node (-r __node:=my_filter) needs its
# own /**/my_filter block.
"""


def _value(v: Any) -> str:
    """``v`` as a YAML scalar or flow list that rcl reads with the same type."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_value(x) for x in v) + ']'
    if isinstance(v, str):
        return json.dumps(v)
    return str(v)


def _comment(p) -> str:
    extra = [f'[{p.unit}]' if p.unit and p.unit != '1' else '', p.range_text()]
    if p.dynamic:
        extra.append('runtime' + (f' ({p.stricter_text()})' if p.stricter_text() else ''))
    return ' '.join([p.description, *[e for e in extra if e]])


def _block(name: str, specs: Sequence[Any], values: dict[str, Any], comments: bool) -> list[str]:
    lines = [f'/**/{name}:' if name != '/**' else '/**:', '  ros__parameters:']
    for p in specs:
        v = values.get(p.name, p.default)
        if isinstance(v, (list, tuple)) and not v:  # rcl cannot type an empty list
            lines.append(f'    # {p.name}: [...]   # {_comment(p)} (empty by default: an '
                         'empty list cannot be written in a params file)')
            continue
        if comments:
            lines.append(f'    # {_comment(p)}')
        lines.append(f'    {p.name}: {_value(v)}')
    return lines


def render(values: dict[str, dict[str, Any]] | None = None) -> str:
    """The params file: the header, each node's block, the lifecycle node's
    copy of filter_node's values, and the ``/**`` block last."""
    values = GEN3_VALUES if values is None else values
    shared = {p.name: p for p in (*robot_params(''), *limit_params())}
    arm = '\n'.join(f'#   {name:<18} ({block}) {why}' for block, name, why in SET_FOR_YOUR_ARM)
    out = [HEADER.format(arm=arm)]
    robot_specs: dict[str, Any] = {}
    for node in NODES:
        specs = [p for p in node_params(node) if p.name not in shared]
        for p in node_params(node):  # the first node's description (filter_node)
            if p.name in shared:
                robot_specs.setdefault(p.name, p)
        out += _block(node, specs, values.get(node, {}), True) + ['']
        if node == 'filter_node':
            out += ['# filter_lifecycle_node (lifecycle:=true in launch/filter.launch.py) is the '
                    'same filter under', '# its own name: the /**/filter_node values (kept equal '
                    'by test/test_docs.py).']
            out += _block('filter_lifecycle_node', specs, values.get(node, {}), False) + ['']
    ordered = [robot_specs.get(n, p) for n, p in shared.items() if n in robot_specs]
    out += _block('/**', ordered, values.get('/**', {}), True)
    return '\n'.join(out) + '\n'


def differences(text: str) -> list[str]:
    """Where ``text`` (a params file) differs from :func:`render` (empty: none)."""
    new, old = render().splitlines(), text.splitlines()
    if new == old:
        return []
    first = next((i for i, (a, b) in enumerate(zip(old, new)) if a != b), min(len(old), len(new)))
    return [f'differs from the code at line {first + 1}: file '
            f'{old[first] if first < len(old) else "<end>"!r}, code '
            f'{new[first] if first < len(new) else "<end>"!r}']
