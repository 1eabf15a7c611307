name: panda_block
robot: package://example-robot-data/robots/panda_description/urdf/panda.urdf
frame: panda_link0
joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
  panda_joint7]
start: [-0.9, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785]
waypoints:
- [0.9, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785]
goal_tolerance: 0.03
time_limit: 30.0
obstacles:
- name: block
  shape: box
  size: [0.15, 0.15, 0.15]
  position: [0.5906489624434303, -1.0621780867667097e-16, 0.1871273430960036]

