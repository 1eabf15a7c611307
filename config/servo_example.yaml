# MoveIt Servo (Jazzy) in front of cbf_filter: Servo's output is the filter's nominal.
# Parameter names as in moveit_servo's config/servo_parameters.yaml (moveit2 branch jazzy,
# commit 4d841063574c31a21f69ae12a39fddb77a7eb984); Servo's node reads them under the
# prefix "moveit_servo". Checked by test/test_integration_configs.py. More in
# docs/integration.md#moveit-servo.
#
# Two blocks, one per way of feeding the filter; use the one you want under the name of
# your Servo node (launch_ros: Node(name=...), ros2 run: -r __node:=...), together with
# your robot_description, robot_description_semantic and kinematics parameters.
#
# (a) /**/servo_node: std_msgs/Float64MultiArray velocities to ~/nominal_command
#     (recommended: each command reaches the filter the moment Servo computes it).
#     data[i] is the velocity of the i-th ACTIVE JOINT OF THE MOVE GROUP, in MoveIt's
#     order; the filter's `joints` parameter must list the same joints in the same order.
# (b) /**/servo_node_trajectory: Servo's default trajectory_msgs/JointTrajectory to
#     ~/nominal_trajectory; the filter maps the first point's velocities by joint name,
#     so the order does not matter.
#
# Topic names are relative: they resolve in Servo's namespace like the filter's own
# names, so Servo and the filter started in one namespace (/arm1) meet there.

/**/servo_node:
  ros__parameters:
    moveit_servo:
      move_group_name: manipulator            # your MoveIt group (Gen3: manipulator)
      command_in_type: speed_units            # twists in m/s and rad/s
      publish_period: 0.01                    # [s] = 1 / the filter's rate_hz (100 Hz)
      max_expected_latency: 0.1               # [s] must be >= 3 x publish_period
      incoming_command_timeout: 0.1           # [s]
      joint_topic: joint_states               # the joint states the filter reads
      # Output: velocities only. Servo refuses a Float64MultiArray with both
      # publish_joint_positions and publish_joint_velocities true (and positions
      # default to true), then exits.
      command_out_type: std_msgs/Float64MultiArray
      command_out_topic: filter_node/nominal_command
      publish_joint_positions: false
      publish_joint_velocities: true
      publish_joint_accelerations: false
      # Servo's own collision scaling: off, the filter keeps the arm clear
      # (docs/integration.md#servos-collision-scaling-and-the-filter). Servo's defaults, for
      # when you turn it on: 10 Hz, slow down within 0.02 m of the scene, 0.01 m of itself.
      check_collisions: false
      collision_check_rate: 10.0                  # [Hz]
      scene_collision_proximity_threshold: 0.02   # [m]
      self_collision_proximity_threshold: 0.01    # [m]

/**/servo_node_trajectory:
  ros__parameters:
    moveit_servo:
      move_group_name: manipulator
      command_in_type: speed_units
      publish_period: 0.01                    # [s]
      # The first point of Servo's trajectory is the oldest of its sliding window, computed
      # up to 2 x max_expected_latency ago: keep it short (>= 3 x publish_period).
      max_expected_latency: 0.05              # [s]
      incoming_command_timeout: 0.1           # [s]
      joint_topic: joint_states
      command_out_type: trajectory_msgs/JointTrajectory
      command_out_topic: filter_node/nominal_trajectory
      publish_joint_positions: true
      publish_joint_velocities: true          # the filter takes the velocities
      publish_joint_accelerations: false
      check_collisions: false
      collision_check_rate: 10.0
      scene_collision_proximity_threshold: 0.02
      self_collision_proximity_threshold: 0.01
