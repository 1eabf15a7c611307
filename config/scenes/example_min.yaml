# Minimal example scene (used by test/test_scene.py).
# Poses are in `frame`; sizes are full lengths (box edges, cylinder length);
# radius is a radius. Orientation: rpy [r, p, y] (URDF convention) or
# quaternion [x, y, z, w].
name: example_min
description: >-
  Gen3 in front of a table top, one ball and one post near the path
  between the two waypoints.
frame: base_link
joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]
start: [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
waypoints:
  - [0.8, 0.40, 3.14, -2.00, 0.0, 0.90, 1.57]
  - [-0.8, 0.40, 3.14, -2.00, 0.0, 0.90, 1.57]
goal_tolerance: 0.02
time_limit: 30.0
obstacles:
  - name: table
    shape: box
    size: [1.5, 1.5, 0.05]
    position: [0.0, 0.0, -0.03]
  - name: ball
    shape: sphere
    radius: 0.05
    position: [0.45, 0.0, 0.35]
  - name: post
    shape: cylinder
    radius: 0.04
    length: 0.6
    position: [0.35, -0.35, 0.3]
    rpy: [0.0, 0.0, 0.0]
