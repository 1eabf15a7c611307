# The design-phase prototype scene (docs/method.md, "The paper taken literally": the three traps): one 5 cm ball
# on the straight joint-space path of the wrist from the home pose. The
# nominal P-controller alone drives the bracelet through the ball.
name: one_ball
description: >-
  Gen3 from its home pose to a pose 0.9 rad to the side; a 5 cm ball sits
  where the bracelet passes half-way.
frame: base_link
joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]
start: [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
waypoints:
  - [0.9, 0.6, 3.14, -1.8, 0.0, 0.96, 1.57]
goal_tolerance: 0.02
time_limit: 15.0
obstacles:
  - name: ball
    shape: sphere
    radius: 0.05
    position: [0.4312, -0.2061, 0.4291]
