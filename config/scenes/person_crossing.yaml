# A person-sized cylinder walking across the arm's path (issue 20), unknown
# to the plan. Nominal: the straight joint-space line of box_in_path. The
# person (r = 0.2 m, 1.7 m tall, axis at x = 0.82) walks along y,
# y(t) = 0.9 sin(2π·0.06 t − 1.319) (0.34 m/s at most): 0.87 m to the side
# at t = 0, across the path at t = 3.5 s (when the unfiltered arm reaches
# it), 0.9 m to the other side at t = 7.7 s. Frame base_link, metres, rad.
name: person_crossing
description: >-
  A person-sized cylinder (radius 0.2 m, height 1.7 m) crossing the end effector's straight path to the goal (the window scene's start and goal, no window) at up to 0.34 m/s, in front of the goal: the arm must wait until it has passed. Meant for `--obstacles cloud`.
frame: base_link
joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]
start: [-0.0083, -0.1713, 3.1540, -1.9980, 0.0213, 0.2567, 1.5511]
waypoints:
  - [-0.0091, 1.0426, 3.1615, -1.6052, 0.0028, 1.0778, 1.5510]
goal_tolerance: 0.03
time_limit: 12.0
obstacles:
  - name: person
    shape: cylinder
    radius: 0.2
    length: 1.7
    position: [0.82, 0.0, 0.85]
    motion: {type: linear, axis: [0.0, 1.0, 0.0], amplitude: 0.9, frequency: 0.06, phase: -1.319}
