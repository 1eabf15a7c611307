"""Batched chain kinematics (cbf_filter.core.robot.kinematics) against pinocchio, and the
body-displacement bound the sampler prunes with."""
from pathlib import Path

import numpy as np
import pinocchio as pin

from cbf_filter.core.robot.kinematics import ChainKinematics
from cbf_filter.core.robot.model import Robot

ROOT = Path(__file__).resolve().parent.parent

# Tilted revolute axis with a rotated origin, a prismatic joint, a continuous
# joint about x: every case the axis detection has to read off the model.
ODD = """<?xml version="1.0"?>
<robot name="odd">
  <link name="base"/>
  <link name="l1"><collision><origin xyz="0.1 0 0.2"/>
    <geometry><box size="0.1 0.05 0.3"/></geometry></collision></link>
  <link name="l2"><collision><origin xyz="0 0.1 0"/>
    <geometry><cylinder radius="0.03" length="0.2"/></geometry></collision></link>
  <link name="l3"><collision><origin xyz="0.05 0 0.1" rpy="0.3 0 0"/>
    <geometry><sphere radius="0.04"/></geometry></collision></link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.4 -0.2 1.0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-3" upper="3" velocity="1.0" effort="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.4" rpy="0 0.5 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.3" upper="0.3" velocity="0.2" effort="1"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.2 0"/><axis xyz="1 0 0"/>
    <limit velocity="2.0" effort="1"/>
  </joint>
</robot>
"""


def _robots(tmp_path):
    p = tmp_path / "odd.urdf"
    p.write_text(ODD)
    return [Robot.from_file(ROOT / "urdf" / "gen3.urdf"), Robot.from_file(p)]


def test_joint_poses_equal_pinocchio(tmp_path):
    rng = np.random.default_rng(0)
    for robot in _robots(tmp_path):
        chain = ChainKinematics.from_robot(robot)
        assert chain is not None
        Q = rng.uniform(-2.5, 2.5, (50, robot.n))
        Q[:, robot.upper < 1] = rng.uniform(-0.3, 0.3, (50, int(np.sum(robot.upper < 1))))
        Rs, ts = chain.joint_poses(Q, robot.n - 1)
        for i in range(len(Q)):
            pin.forwardKinematics(robot.model, robot.data, robot.to_pin(Q[i]))
            for k, j in enumerate(robot.joint_ids):
                M = robot.data.oMi[j]
                np.testing.assert_allclose(Rs[k][i], M.rotation, atol=1e-12)
                np.testing.assert_allclose(ts[k][i], M.translation, atol=1e-12)
        if robot.n == 3:
            assert chain.prismatic.tolist() == [False, True, False]


def test_displacement_bounds_every_point_of_the_body(tmp_path):
    """δ ≥ the largest displacement of points sampled on each body's bounding
    sphere, and not far above it (the bound is the sphere's exact worst case
    up to the rotation term's triangle inequality)."""
    rng = np.random.default_rng(1)
    for robot in _robots(tmp_path):
        chain = ChainKinematics.from_robot(robot)
        bodies = [b for b in robot.bodies if b.joint >= 0]
        qc = rng.uniform(-1, 1, robot.n) * 0.2
        Q = qc + 0.05 * rng.uniform(-1, 1, (30, robot.n))
        delta = np.column_stack([m.displacement() for m in chain.body_motion(Q, qc, bodies)])
        U = rng.standard_normal((200, 3))
        U /= np.linalg.norm(U, axis=1, keepdims=True)
        ratios = []
        for col, b in enumerate(bodies):
            pts = b.local_center + b.radius * U  # on the bounding sphere, joint frame
            pin.forwardKinematics(robot.model, robot.data, robot.to_pin(qc))
            M0 = robot.data.oMi[robot.joint_ids[b.joint]].copy()
            for i in range(len(Q)):
                pin.forwardKinematics(robot.model, robot.data, robot.to_pin(Q[i]))
                Mi = robot.data.oMi[robot.joint_ids[b.joint]]
                moved = np.linalg.norm((Mi.rotation @ pts.T).T + Mi.translation
                                       - (M0.rotation @ pts.T).T - M0.translation, axis=1).max()
                assert delta[i, col] >= moved - 1e-12
                ratios.append(moved / delta[i, col])
        assert np.median(ratios) > 0.6
