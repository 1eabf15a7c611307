# ros2_control (Jazzy) controllers behind cbf_filter, for a Gen3 whose hardware exports a
# velocity command interface and position + velocity state interfaces per joint.
# Names as in the jazzy sources of ros2_controllers (ed360c97d6e9e74cb884e3e39a949d987cd15c11)
# and ros2_control's controller_manager (9ffbf97fd6798085db22797fed44da59089dc10a); checked by
# test/test_integration_configs.py. Give it to the controller manager (ros2_control_node
# --ros-args --params-file ...). More in docs/integration.md#ros2_control.
#
# Two ways in, one active at a time (both claim joint_N/velocity):
#   forward_velocity_controller  <- command_watchdog <- ~/filtered_command (Float64MultiArray)
#   joint_trajectory_controller  <- ~/filtered_trajectory (JointTrajectory ending at rest)
#   ros2 run controller_manager spawner joint_state_broadcaster forward_velocity_controller
#   ros2 run controller_manager spawner --inactive joint_trajectory_controller
#
# A Float64MultiArray whose length is not the number of joints makes the forward command
# controller's update() return ERROR, and the controller manager then DEACTIVATES the
# controller (its on_deactivate commands zero velocity); it stays inactive until it is
# activated again. The filter sends one value per joint; command_watchdog with joint_count
# set replaces a command of another length by zeros of the right one.
# Keys are /**/<name>: they apply in any namespace (docs/integration.md#namespaces).

/**/controller_manager:
  ros__parameters:
    update_rate: 100  # [Hz] int; the filter's controller_rate_hz (config/gen3_filter.yaml) is this
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    forward_velocity_controller:
      type: velocity_controllers/JointGroupVelocityController
    joint_trajectory_controller:
      type: joint_trajectory_controller/JointTrajectoryController

/**/forward_velocity_controller:
  ros__parameters:
    # The filter's `joints`, in the same order: data[i] goes to joints[i]. (The interface,
    # velocity, is fixed by JointGroupVelocityController.)
    joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]

/**/joint_trajectory_controller:
  ros__parameters:
    joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]
    command_interfaces: [velocity]
    state_interfaces: [position, velocity]
    interpolation_method: splines        # reproduces the filter's knots exactly (cubic)
    allow_nonzero_velocity_at_trajectory_end: false  # the filter's trajectories end at rest
    cmd_timeout: 0.0                     # off: every trajectory already ends at rest
    constraints:
      stopped_velocity_tolerance: 0.01   # [rad/s]
      goal_time: 0.0
    # Velocity command interface alone: the controller commands ff_velocity_scale x the
    # trajectory's velocity + PID(position error). ff 1.0 and no PID send the velocity the
    # filter verified; a position gain adds velocity the filter did not choose.
    gains:
      joint_1: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_2: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_3: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_4: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_5: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_6: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
      joint_7: {p: 0.0, i: 0.0, d: 0.0, ff_velocity_scale: 1.0}
