"""Parameter names, types and choices of the Jazzy packages the configs in
config/ are for, written down by hand from their sources (the commits below).

Each entry: ``name -> (type, rule)``; type is the generate_parameter_library
type (``bool``, ``int``, ``double``, ``string``, ``string_array``,
``double_array``); rule is None, a tuple of allowed strings (``one_of``), or
``('>', x)`` / ``('>=', x)`` / ``('[]', lo, hi)`` (``gt``, ``gt_eq``,
``bounds``; for arrays, ``lower_element_bounds`` as ``('>=', x)`` on each
element). Names of nested parameters are dotted (``scale.linear``);
``__map_joints`` entries are spelled ``<joint>`` (one per joint of
``joints``).

When one of these packages changes its parameters, read the new source and
update the entry and its commit: nothing here is fetched at test time.
"""

# moveit/moveit2, branch jazzy at 4d841063574c31a21f69ae12a39fddb77a7eb984
# (moveit_servo last changed in 1ade0e9dcf50dbbbc3a984b995c786cf12736235):
# moveit_ros/moveit_servo/config/servo_parameters.yaml (generate_parameter_library);
# servo_node.cpp reads them with the prefix "moveit_servo"; Servo::validateParams
# (src/servo.cpp) adds the cross-parameter checks in servo_refusals() below, and
# the constructor exits on any of them ("Got invalid parameters, exiting.").
SERVO_COMMIT = '4d841063574c31a21f69ae12a39fddb77a7eb984'
SERVO_PREFIX = 'moveit_servo'
SERVO = {
    'thread_priority': ('int', ('>=', 0)),
    'publish_period': ('double', ('>', 0.0)),
    'max_expected_latency': ('double', ('>', 0.0)),
    'move_group_name': ('string', None),
    'active_subgroup': ('string', None),
    'pose_command_in_topic': ('string', None),
    'cartesian_command_in_topic': ('string', None),
    'joint_command_in_topic': ('string', None),
    'command_in_type': ('string', ('unitless', 'speed_units')),
    'scale.linear': ('double', None),
    'scale.rotational': ('double', None),
    'scale.joint': ('double', None),
    'incoming_command_timeout': ('double', None),
    'apply_twist_commands_about_ee_frame': ('bool', None),
    'pose_tracking.linear_tolerance': ('double', ('>', 0.0)),
    'pose_tracking.angular_tolerance': ('double', ('>', 0.0)),
    'status_topic': ('string', None),
    'command_out_topic': ('string', None),
    'command_out_type': ('string', ('trajectory_msgs/JointTrajectory',
                                    'std_msgs/Float64MultiArray')),
    'publish_joint_positions': ('bool', None),
    'publish_joint_velocities': ('bool', None),
    'publish_joint_accelerations': ('bool', None),
    'monitored_planning_scene_topic': ('string', None),
    'joint_topic': ('string', None),
    'check_octomap_collisions': ('bool', None),
    'is_primary_planning_scene_monitor': ('bool', None),
    'use_smoothing': ('bool', None),
    'smoothing_filter_plugin_name': ('string', None),
    'check_collisions': ('bool', None),
    'self_collision_proximity_threshold': ('double', ('>', 0.0)),
    'scene_collision_proximity_threshold': ('double', ('>', 0.0)),
    'collision_check_rate': ('double', ('>=', 0.0)),
    'lower_singularity_threshold': ('double', ('>', 0.0)),
    'hard_stop_singularity_threshold': ('double', ('>', 0.0)),
    'leaving_singularity_threshold_multiplier': ('double', ('>', 0.0)),
    'singularity_step_scale': ('double', ('>', 0.0)),
    'halt_all_joints_in_joint_mode': ('bool', None),
    'halt_all_joints_in_cartesian_mode': ('bool', None),
    'joint_limit_margins': ('double_array', ('>=', 0.0)),
    'override_velocity_scaling_factor': ('double', ('[]', 0.0, 1.0)),
}
# The defaults validateParams sees for what a file leaves out.
SERVO_DEFAULTS = {
    'publish_period': 0.01, 'max_expected_latency': 0.1,
    'command_out_type': 'trajectory_msgs/JointTrajectory',
    'command_out_topic': '/panda_arm_controller/joint_trajectory',
    'publish_joint_positions': True, 'publish_joint_velocities': True,
    'publish_joint_accelerations': False, 'check_collisions': True,
    'collision_check_rate': 10.0, 'scene_collision_proximity_threshold': 0.02,
    'self_collision_proximity_threshold': 0.01, 'lower_singularity_threshold': 17.0,
    'hard_stop_singularity_threshold': 30.0,
}
SERVO_MIN_POINTS_FOR_TRAJ_MSG = 3  # include/moveit_servo/utils/common.hpp


def servo_refusals(p: dict) -> list[str]:
    """The parameter checks of Servo::validateParams that need no robot model
    (move_group_name, active_subgroup and the size of joint_limit_margins need
    one), on ``p`` completed with Servo's defaults. Each entry is one reason
    Servo would exit at start-up."""
    v = dict(SERVO_DEFAULTS, **p)
    out = []
    if v['hard_stop_singularity_threshold'] <= v['lower_singularity_threshold']:
        out.append('hard_stop_singularity_threshold <= lower_singularity_threshold')
    if not (v['publish_joint_positions'] or v['publish_joint_velocities']
            or v['publish_joint_accelerations']):
        out.append('publish_joint_positions/velocities/accelerations all false')
    if (v['command_out_type'] == 'std_msgs/Float64MultiArray' and v['publish_joint_positions']
            and v['publish_joint_velocities']):
        out.append('Float64MultiArray with publish_joint_positions and '
                   'publish_joint_velocities both true')
    if v['scene_collision_proximity_threshold'] < v['self_collision_proximity_threshold']:
        out.append('scene_collision_proximity_threshold < self_collision_proximity_threshold')
    if v['max_expected_latency'] / SERVO_MIN_POINTS_FOR_TRAJ_MSG < v['publish_period']:
        out.append('publish_period > max_expected_latency / 3')
    return out


# ros-controls/ros2_controllers, branch jazzy at ed360c97d6e9e74cb884e3e39a949d987cd15c11.
ROS2_CONTROLLERS_COMMIT = 'ed360c97d6e9e74cb884e3e39a949d987cd15c11'
# forward_command_controller/src/forward_command_controller_parameters.yaml;
# velocity_controllers::JointGroupVelocityController sets interface_name to
# "velocity" itself (src/joint_group_velocity_controller.cpp).
FORWARD_COMMAND = {
    'joints': ('string_array', None),
    'interface_name': ('string', None),
}
# joint_trajectory_controller/src/joint_trajectory_controller_parameters.yaml
_JTC_INTERFACES = ('position', 'velocity', 'acceleration', 'effort')
JOINT_TRAJECTORY = {
    'joints': ('string_array', None),
    'command_joints': ('string_array', None),
    'command_interfaces': ('string_array', _JTC_INTERFACES),
    'state_interfaces': ('string_array', ('position', 'velocity', 'acceleration')),
    'speed_scaling.initial_scaling_factor': ('double', ('>=', 0.0)),
    'speed_scaling.state_interface': ('string', None),
    'speed_scaling.command_interface': ('string', None),
    'allow_partial_joints_goal': ('bool', None),
    'open_loop_control': ('bool', None),
    'interpolate_from_desired_state': ('bool', None),
    'allow_integration_in_goal_trajectories': ('bool', None),
    'set_last_command_interface_value_as_state_on_activation': ('bool', None),
    'action_monitor_rate': ('double', ('>=', 0.1)),
    'interpolation_method': ('string', ('splines', 'none')),
    'allow_nonzero_velocity_at_trajectory_end': ('bool', None),
    'cmd_timeout': ('double', None),
    'gains.<joint>.p': ('double', None),
    'gains.<joint>.i': ('double', None),
    'gains.<joint>.d': ('double', None),
    'gains.<joint>.i_clamp': ('double', None),
    'gains.<joint>.i_clamp_max': ('double', None),
    'gains.<joint>.i_clamp_min': ('double', None),
    'gains.<joint>.ff_velocity_scale': ('double', None),
    'gains.<joint>.u_clamp_max': ('double', None),
    'gains.<joint>.u_clamp_min': ('double', None),
    'gains.<joint>.antiwindup_strategy': ('string', ('back_calculation',
                                                     'conditional_integration', 'legacy',
                                                     'none')),
    'gains.<joint>.tracking_time_constant': ('double', None),
    'gains.<joint>.error_deadband': ('double', None),
    'constraints.stopped_velocity_tolerance': ('double', None),
    'constraints.goal_time': ('double', ('>=', 0.0)),
    'constraints.decelerate_on_cancel': ('bool', None),
    'constraints.<joint>.trajectory': ('double', None),
    'constraints.<joint>.goal': ('double', None),
    'constraints.<joint>.max_deceleration_on_cancel': ('double', ('>=', 0.0)),
}


def jtc_interface_refusals(command: list, state: list) -> list[str]:
    """joint_trajectory_controller's interface combination checks
    (include/joint_trajectory_controller/validate_jtc_parameters.hpp)."""
    out = []
    if 'velocity' in command and len(command) > 1 and 'position' not in command:
        out.append("'velocity' command interface alone or with 'position'")
    if 'acceleration' in command and 'velocity' not in command and 'position' not in command:
        out.append("'acceleration' command interface needs 'velocity' and 'position'")
    if 'effort' in command and not (len(command) == 1
                                    or (len(command) == 2 and 'position' in command)):
        out.append("'effort' command interface alone or with 'position'")
    if 'velocity' in state and 'position' not in state:
        out.append("'velocity' state interface needs 'position'")
    if 'acceleration' in state and not ('position' in state and 'velocity' in state):
        out.append("'acceleration' state interface needs 'position' and 'velocity'")
    return out


# ros-controls/ros2_control, branch jazzy at 9ffbf97fd6798085db22797fed44da59089dc10a:
# controller_manager/src/controller_manager_parameters.yaml (the top-level
# ones used here) and controller_manager.cpp, which reads "<controller>.type",
# "<controller>.params_file" and "<controller>.fallback_controllers".
ROS2_CONTROL_COMMIT = '9ffbf97fd6798085db22797fed44da59089dc10a'
CONTROLLER_MANAGER = {
    'update_rate': ('int', ('>', 0)),
    'enforce_command_limits': ('bool', None),
    'handle_exceptions': ('bool', None),
    '<controller>.type': ('string', None),
    '<controller>.params_file': ('string', None),
    '<controller>.fallback_controllers': ('string_array', None),
}
# Plugin names (the <class name=...> of each package's plugin XML, same commit).
CONTROLLER_TYPES = (
    'velocity_controllers/JointGroupVelocityController',
    'joint_trajectory_controller/JointTrajectoryController',
    'joint_state_broadcaster/JointStateBroadcaster',
)

# ros/diagnostics, branch ros2-jazzy at 31372a2bd07b89ee4b77e7c60c7fdc00f7df5f11:
# diagnostic_aggregator/src/aggregator.cpp (node "analyzers", top-level keys),
# src/analyzer_group.cpp (children under "analyzers", each with "type"),
# src/generic_analyzer.cpp (the GenericAnalyzer keys; the matching ones are
# read with as_string_array(), so they must be lists).
DIAGNOSTICS_COMMIT = '31372a2bd07b89ee4b77e7c60c7fdc00f7df5f11'
AGGREGATOR_NODE = 'analyzers'
AGGREGATOR = {
    'pub_rate': ('double', None),
    'path': ('string', None),
    'other_as_errors': ('bool', None),
    'history_depth': ('int', None),
    'critical': ('bool', None),
}
GENERIC_ANALYZER = {
    'type': ('string', None),
    'path': ('string', None),
    'find_and_remove_prefix': ('string_array', None),
    'remove_prefix': ('string_array', None),
    'startswith': ('string_array', None),
    'contains': ('string_array', None),
    'expected': ('string_array', None),
    'regex': ('string_array', None),
    'timeout': ('double', None),
    'num_items': ('int', None),
    'discard_stale': ('bool', None),
}
ANALYZER_GROUP = {'type': ('string', None), 'path': ('string', None)}  # + 'analyzers'
ANALYZER_TYPES = ('diagnostic_aggregator/GenericAnalyzer', 'diagnostic_aggregator/AnalyzerGroup')
