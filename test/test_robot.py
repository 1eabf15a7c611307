"""Robot loading: FK against the published Gen3 kinematics, errors, conversions."""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from cbf_filter.core.robot.model import Robot, RobotLoadError

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "urdf" / "gen3.urdf"
JOINTS = [f"joint_{i}" for i in range(1, 8)]
PI = math.pi

# GEN3.md: parent -> child = Trans(xyz) · RPY(rpy) · Rz(q)
GEN3 = [
    ("shoulder_link", (0, 0, 0.15643), (PI, 0, 0)),
    ("half_arm_1_link", (0, 0.005375, -0.12838), (PI / 2, 0, 0)),
    ("half_arm_2_link", (0, -0.21038, -0.006375), (-PI / 2, 0, 0)),
    ("forearm_link", (0, 0.006375, -0.21038), (PI / 2, 0, 0)),
    ("spherical_wrist_1_link", (0, -0.20843, -0.006375), (-PI / 2, 0, 0)),
    ("spherical_wrist_2_link", (0, 0.00017505, -0.10593), (PI / 2, 0, 0)),
    ("bracelet_link", (0, -0.10593, -0.00017505), (-PI / 2, 0, 0)),
]
EE = ((0, 0, -0.0615250), (PI, 0, 0))


def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _T(xyz=(0, 0, 0), rpy=(0, 0, 0), qz=0.0):
    T = np.eye(4)
    # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
    T[:3, :3] = _rot("z", rpy[2]) @ _rot("y", rpy[1]) @ _rot("x", rpy[0]) @ _rot("z", qz)
    T[:3, 3] = xyz
    return T


def reference_fk(q, digits=None):
    """World transforms of every link from GEN3.md's table, by hand.
    ``digits``: round the rpy angles as the URDF writes them (π/2 as
    1.57079633, 8 decimals)."""
    rnd = (lambda v: tuple(round(a, digits) for a in v)) if digits else (lambda v: v)
    out, T = {}, np.eye(4)
    for (link, xyz, rpy), qi in zip(GEN3, q):
        T = T @ _T(xyz, rnd(rpy), qi)
        out[link] = T.copy()
    out["end_effector_link"] = T @ _T(EE[0], rnd(EE[1]))
    return out


@pytest.fixture(scope="module")
def gen3():
    return Robot.from_file(URDF)


def test_gen3_joint_order_and_limits(gen3):
    assert gen3.joint_names == JOINTS
    assert gen3.n == 7
    assert list(gen3.continuous) == [True, False, True, False, True, False, True]
    np.testing.assert_allclose(gen3.velocity, [1.3963] * 4 + [1.2218] * 3, atol=1e-4)
    np.testing.assert_allclose(gen3.upper[[1, 3, 5]], [2.41, 2.66, 2.23], atol=1e-9)


@pytest.mark.parametrize("seed", range(6))
def test_fk_matches_published_kinematics(gen3, seed):
    rng = np.random.default_rng(seed)
    q = np.zeros(7) if seed == 0 else rng.uniform(-2.2, 2.2, 7)
    if seed == 1:
        q = np.array([0, 0.26, 3.14, -2.27, 0, 0.96, 1.57])
    # gen3.urdf writes every number at full double precision: the product of
    # the GEN3.md transforms (exact π) must agree to 1e-9 m.
    exact = reference_fk(q)
    for link, T in exact.items():
        M = gen3.frame_placement(q, link)
        assert np.abs(M.translation - T[:3, 3]).max() < 1e-9, link
        assert np.abs(M.rotation - T[:3, :3]).max() < 1e-9, link


def test_fk_total_lengths_match_dh(gen3):
    # GEN3.md check: at q = 0 the arm is straight up, d1 + d3 + d5 + d7 up to the end effector.
    T = reference_fk(np.zeros(7))["bracelet_link"]
    M = gen3.frame_placement(np.zeros(7), "bracelet_link")
    np.testing.assert_allclose(M.translation, T[:3, 3], atol=1e-9)
    # Kinova's modified-DH lengths d1 + d3 + d5 + d7 = 1.1873 m sum to the
    # end-effector frame (the bracelet sits 0.0615 m below it).
    E = gen3.frame_placement(np.zeros(7), "end_effector_link").translation
    assert abs(E[2] - (0.2848 + 0.4208 + 0.3143 + 0.1674)) < 1e-3
    assert abs(E[2] - M.translation[2] - 0.061525) < 1e-9


def test_to_pin_from_pin_round_trip(gen3):
    assert gen3.model.nq == 11 and gen3.model.nv == 7 and gen3.n == 7
    rng = np.random.default_rng(3)
    Q = rng.uniform(-3.1, 3.1, (50, 7))
    QP = gen3.to_pin(Q)
    assert QP.shape == (50, 11)
    np.testing.assert_allclose(gen3.from_pin(QP), Q, atol=1e-12)
    q = Q[0]
    np.testing.assert_allclose(gen3.from_pin(gen3.to_pin(q)), q, atol=1e-12)
    # cos/sin pairs are unit vectors for the four continuous joints
    for k in np.flatnonzero(gen3.continuous):
        i = gen3.idx_q[k]
        np.testing.assert_allclose(QP[:, i] ** 2 + QP[:, i + 1] ** 2, 1.0, atol=1e-12)
    # a continuous angle beyond π comes back wrapped
    q2 = q.copy()
    q2[0] += 2 * PI
    np.testing.assert_allclose(gen3.from_pin(gen3.to_pin(q2)), q, atol=1e-12)


def test_to_pin_of_one_configuration_is_its_row_of_the_batch(gen3):
    """The one-configuration path gives bit for bit the batched rows (the
    filter's results must not depend on which of the two computed them)."""
    rng = np.random.default_rng(5)
    Q = rng.uniform(-20.0, 20.0, (2000, 7)) * rng.choice([1e-6, 1e-2, 1.0], (2000, 1))
    QP = gen3.to_pin(Q)
    for q, row in zip(Q, QP):
        one = gen3.to_pin(q)
        assert one.shape == (11,) and np.array_equal(one, row)
    assert gen3.to_pin(list(Q[0])).shape == (11,)


def _one_line_naming(exc, *words):
    msg = str(exc.value)
    assert "\n" not in msg and msg.strip() == msg
    for w in words:
        assert w in msg, (w, msg)


def test_nonexistent_path(tmp_path):
    p = tmp_path / "nope.urdf"
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(p)
    _one_line_naming(e, "nope.urdf", "not found")


def test_malformed_urdf(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>\n\n")
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(p)
    _one_line_naming(e, "bad.urdf", "malformed")


def test_empty_urdf():
    with pytest.raises(RobotLoadError) as e:
        Robot.from_string("  \n", source="desc")
    _one_line_naming(e, "empty")


def test_missing_joint():
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(URDF, joints=JOINTS[:6] + ["joint_8"])
    _one_line_naming(e, "joint_8", "not a movable joint")


def test_joint_without_velocity_limit(tmp_path):
    xml = URDF.read_text()
    xml2 = re.sub(r'velocity="[0-9.]+"', 'velocity="0"', xml, count=1)
    assert xml2 != xml
    with pytest.raises(RobotLoadError) as e:
        Robot.from_string(xml2, source="gen3-broken")
    _one_line_naming(e, "gen3-broken", "velocity")


def test_reduced_model_with_extra_joint(gen3):
    xml = URDF.read_text()
    extra = """
  <link name="finger_link">
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.02 0.02 0.04"/></geometry></collision>
  </link>
  <joint name="finger_joint" type="prismatic">
    <parent link="end_effector_link"/><child link="finger_link"/>
    <origin xyz="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" velocity="0.1" effort="10"/>
  </joint>
</robot>"""
    xml = xml.replace("</robot>", extra)
    full = Robot.from_string(xml)
    assert full.n == 8 and "finger_joint" in full.joint_names
    red = Robot.from_string(xml, joints=JOINTS)
    assert red.n == 7 and red.model.nq == 11 and red.joint_names == JOINTS
    q = np.array([0.3, 0.5, -1.0, -2.0, 0.4, 1.0, 1.57])
    for link in ("bracelet_link", "end_effector_link"):
        a, b = red.frame_placement(q, link), gen3.frame_placement(q, link)
        np.testing.assert_allclose(a.translation, b.translation, atol=1e-12)
    # the locked finger's body still moves with the arm (fixed to the last joint)
    assert any(b.link == "finger_link" and b.joint == 6 for b in red.bodies)
