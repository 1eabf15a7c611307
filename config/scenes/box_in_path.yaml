# A box left in the arm's way (issue 20): the plan does not know it. The
# nominal turns joint_1 from -0.9 to 0.9 rad with the arm stretched out in
# front (the window scene's goal posture): the wrist sweeps an arc at
# z = 0.22 m through the box, which stands on the floor in front of the
# robot. Start and goal keep ~0.4 m from it. Frame base_link, metres, rad.
# Camera pose for `bench --obstacles cloud`: cbf_filter/tools/bench/cloud.py.
name: box_in_path
description: >-
  A 0.20 x 0.12 x 0.30 m box standing in front of the robot (centre (0.62, 0, 0.15)), across the arc the wrist sweeps when joint_1 turns from -0.9 to 0.9 rad with the arm stretched out (end effector at 0.65 m, z = 0.22 m). The straight joint-space nominal runs 45 mm into it; the goal lies behind it. Nothing in the nominal leads around the box: a safe filter stops in front of it. Meant for `--obstacles cloud` (the filter sees it only through the simulated depth camera); with `--obstacles primitives` it is the same scene described.
frame: base_link
joints: [joint_1, joint_2, joint_3, joint_4, joint_5, joint_6, joint_7]
start: [-0.9, 1.0426, 3.1615, -1.6052, 0.0028, 1.0778, 1.5510]
waypoints:
  - [0.9, 1.0426, 3.1615, -1.6052, 0.0028, 1.0778, 1.5510]
goal_tolerance: 0.03
time_limit: 6.0
obstacles:
  - name: box
    shape: box
    size: [0.20, 0.12, 0.30]
    position: [0.62, 0.0, 0.15]
