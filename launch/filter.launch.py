"""Launch cbf_filter's filter_node on one of its two routes to the arm.

    ros2 launch cbf_filter filter.launch.py params_file:=my_arm_filter.yaml \\
        trajectory_command:=/joint_trajectory_controller/joint_trajectory
    ros2 launch cbf_filter filter.launch.py params_file:=my_arm_filter.yaml route:=velocity \\
        velocity_command:=/my_velocity_controller/commands

``route`` picks how filtered commands reach the controller:

* ``trajectory`` (the default): the filter's JointTrajectory goes to
  ``trajectory_command`` (joint_trajectory_controller); each one comes to rest
  by itself, so no watchdog is started.
* ``velocity``: ``command_watchdog`` forwards the filter's Float64MultiArray to
  ``velocity_command`` (a forward velocity controller) and stops the arm when a
  command expires or the filter goes quiet.

No combination of arguments sends the filter's ``~/filtered_command`` to a
velocity controller without the watchdog: a forward controller keeps executing
the last command it got, so a filter that dies would leave the arm moving.
The former ``use_watchdog`` argument is refused with the line that says so.

Other arguments (``--show-args``): the parameters file (default: the installed
config/gen3_filter.yaml, whose ``/**/<node>`` keys apply in any namespace), the
namespace, ``lifecycle:=true`` for the managed ``filter_lifecycle_node`` (its
transitions are left to a lifecycle manager or ``ros2 lifecycle set``), a few
parameter overrides (empty: the file's value), and where each topic goes.
Topic arguments are names as ``-r`` takes them: relative ones resolve in the
nodes' namespace, ``~/x`` under the node.

The node layout is :func:`node_specs`, plain Python without the launch
packages (test/test_launch.py checks it); :func:`generate_launch_description`
wraps it in launch_ros actions. docs/integration.md#launch.
"""
from __future__ import annotations

import os

PACKAGE = 'cbf_filter'

# name: (default, description)
ARGUMENTS = {
    'params_file': ('', 'Parameters file; empty = config/gen3_filter.yaml of the package'),
    'namespace': ('', 'Namespace of both nodes; empty = the root namespace'),
    'route': ('trajectory', 'How commands reach the arm: trajectory (filter -> '
              'joint_trajectory_controller) | velocity (filter -> command_watchdog -> forward '
              'velocity controller)'),
    'use_watchdog': ('', 'Removed: a velocity controller is only ever fed through the watchdog; '
                     'use route:=trajectory or route:=velocity'),
    'lifecycle': ('false', 'Start filter_lifecycle_node (a managed node: something must '
                  'configure and activate it) in place of filter_node (true | false)'),
    'scene_file': ('', 'filter_node scene_file override; empty = the parameters file\'s'),
    'watchdog_timeout': ('', 'command_watchdog timeout override [s]; empty = the file\'s'),
    'watchdog_joint_count': ('', 'command_watchdog joint_count override; empty = the file\'s'),
    'nominal_command': ('~/nominal_command', 'Topic of the Float64MultiArray nominal '
                        '(MoveIt Servo: its command_out_topic)'),
    'nominal_trajectory': ('~/nominal_trajectory', 'Topic of the JointTrajectory nominal '
                           '(MoveIt Servo\'s default output type)'),
    'joint_states': ('joint_states', 'Topic of the sensor_msgs/JointState input'),
    'obstacles': ('obstacles', 'Topic of the visualization_msgs/MarkerArray obstacles'),
    'velocity_command': ('forward_velocity_controller/commands', 'route:=velocity: where the '
                         'watchdog sends the command (the velocity controller\'s ~/commands)'),
    'trajectory_command': ('joint_trajectory_controller/joint_trajectory', 'route:=trajectory: '
                           'where the filter\'s JointTrajectory goes'),
}

# The topic names each node uses (as it creates them) -> the argument they are remapped to.
FILTER_REMAPS = {
    '~/nominal_command': 'nominal_command',
    '~/nominal_trajectory': 'nominal_trajectory',
    'joint_states': 'joint_states',
    'obstacles': 'obstacles',
}
# route:=trajectory only: the trajectory goes to the controller. (No route remaps the
# filter's ~/filtered_command: on the velocity route the watchdog reads it.)
TRAJECTORY_REMAPS = {'~/filtered_trajectory': 'trajectory_command'}
ROUTES = ('trajectory', 'velocity')
WATCHDOG_REMAPS = {'forward_velocity_controller/commands': 'velocity_command'}
# The watchdog's input, the filter's ~/filtered_command: where it is under each filter name.
WATCHDOG_INPUT = 'filter_node/filtered_command'
FILTERS = {'false': 'filter_node', 'true': 'filter_lifecycle_node'}  # lifecycle -> executable
# Parameter -> (argument, type): set only when the argument is not empty.
FILTER_OVERRIDES = {'scene_file': ('scene_file', str)}
WATCHDOG_OVERRIDES = {'timeout': ('watchdog_timeout', float),
                      'joint_count': ('watchdog_joint_count', int)}


def _remaps(table: dict[str, str], args: dict[str, str]) -> list[tuple[str, str]]:
    """``(from, to)`` for every entry whose argument names another topic."""
    return [(src, args[arg]) for src, arg in table.items() if args[arg] and args[arg] != src]


def _overrides(table: dict, args: dict[str, str]) -> dict:
    out = {}
    for name, (arg, kind) in table.items():
        if args[arg] != '':
            try:
                out[name] = kind(args[arg])
            except ValueError:
                raise ValueError(f'launch argument {arg}: {args[arg]!r} is not '
                                 f'{kind.__name__}') from None
    return out


def _flag(args: dict[str, str], name: str) -> str:
    value = args[name].strip().lower()
    if value not in ('true', 'false'):
        raise ValueError(f'launch argument {name}: {args[name]!r} is not true or false')
    return value


def _route(args: dict[str, str]) -> str:
    if args['use_watchdog'] != '':
        raise ValueError('launch argument use_watchdog: removed; the velocity controller is fed '
                         'only through command_watchdog: use route:=trajectory '
                         '(joint_trajectory_controller) or route:=velocity (watchdog)')
    route = args['route'].strip().lower()
    if route not in ROUTES:
        raise ValueError(f"launch argument route: {args['route']!r} is not one of "
                         f"{' | '.join(ROUTES)}")
    return route


def node_specs(args: dict[str, str], share_dir: str) -> list[dict]:
    """The nodes to start, as keyword arguments of ``launch_ros.actions.Node``.

    Args:
        args: every name of :data:`ARGUMENTS` with its (string) value.
        share_dir: the package's share directory (for the default params file).
    """
    unknown = set(args) - set(ARGUMENTS)
    if unknown:
        raise ValueError(f'unknown launch arguments: {sorted(unknown)}')
    args = {k: args.get(k, d) for k, (d, _) in ARGUMENTS.items()}
    route, filter_exe = _route(args), FILTERS[_flag(args, 'lifecycle')]
    params = args['params_file'] or os.path.join(share_dir, 'config', 'gen3_filter.yaml')
    filter_remaps = dict(FILTER_REMAPS, **(TRAJECTORY_REMAPS if route == 'trajectory' else {}))
    specs = [dict(executable=filter_exe, name=filter_exe, namespace=args['namespace'],
                  parameters=[params, _overrides(FILTER_OVERRIDES, args)],
                  remappings=_remaps(filter_remaps, args))]
    if route == 'velocity':
        specs.append(dict(executable='command_watchdog', name='command_watchdog',
                          namespace=args['namespace'],
                          parameters=[params, _overrides(WATCHDOG_OVERRIDES, args)],
                          remappings=_remaps(WATCHDOG_REMAPS, args)))
        if filter_exe != 'filter_node':
            specs[-1]['remappings'].append((WATCHDOG_INPUT, f'{filter_exe}/filtered_command'))
    for spec in specs:
        spec['parameters'] = [p for p in spec['parameters'] if p]  # no empty dict
    return specs


def _launch_setup(context, *_args, **_kwargs):
    from ament_index_python.packages import get_package_share_directory
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    return [Node(package=PACKAGE, output='screen', emulate_tty=True, **spec)
            for spec in node_specs(values, get_package_share_directory(PACKAGE))]


def generate_launch_description():
    """The entry point of ``ros2 launch``."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_launch_setup)])
