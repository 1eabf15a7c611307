name: ur5_block
robot: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
frame: world
joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint,
  wrist_3_joint]
start: [-0.9, -1.3, 1.6, -1.9, -1.57, 0.0]
waypoints:
- [0.9, -1.3, 1.6, -1.9, -1.57, 0.0]
goal_tolerance: 0.03
time_limit: 30.0
obstacles:
- name: block
  shape: box
  size: [0.1, 0.1, 0.1]
  position: [0.5830273815513822, 0.10915, 0.2828029337222057]

