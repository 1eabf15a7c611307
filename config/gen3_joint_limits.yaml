# Kinova Gen3 (7 DoF) joint acceleration limits, in MoveIt's joint_limits.yaml layout.
#
# Values: Kinova's ROS 2 driver, ros2_kortex, package kinova_gen3_7dof_robotiq_2f_85_moveit_config,
# config/joint_limits.yaml (8.6 rad/s² on every joint; no jerk limits given). The filter reads only
# the acceleration and jerk keys; velocity and position limits come from the URDF.
# Use your own arm's file instead (filter_node's joint_limits_file, package:// allowed).
joint_limits:
  joint_1: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_2: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_3: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_4: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_5: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_6: {has_acceleration_limits: true, max_acceleration: 8.6}
  joint_7: {has_acceleration_limits: true, max_acceleration: 8.6}
