"""Public arms as their vendors ship them (example-robot-data 6.0.0: Panda,
UR5) through the core: package:// through the ament index or explicit
folders, XML declarations, SRDFs in ../srdf/, mimic joints, file:// and
relative meshes, and one-line errors for what is really broken."""
import shutil

import numpy as np
import pytest

import cbf_filter.core.robot.description as description
from arms import PANDA_JOINTS, UR5_JOINTS, cmeel_prefix, panda_urdf, ur5_urdf
from cbf_filter.core.robot.model import Robot, RobotLoadError


@pytest.fixture
def no_pip_prefix(monkeypatch):
    """Only AMENT_PREFIX_PATH / package_dirs may find the package (this
    venv's own cmeel prefix is searched by default)."""
    monkeypatch.setattr(description, 'pip_prefixes', lambda: [])
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    monkeypatch.delenv('ROS_PACKAGE_PATH', raising=False)


def _one_line(exc, *words):
    msg = str(exc.value)
    assert '\n' not in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_panda_through_ament_prefix_path(no_pip_prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(cmeel_prefix()))
    r = Robot.from_file(panda_urdf(), joints=PANDA_JOINTS)
    assert r.name == 'panda' and r.joint_names == PANDA_JOINTS
    assert r.srdf_source.endswith('panda_description/srdf/panda.srdf')  # ../srdf/, not beside
    assert any('convex hulls' in n for n in r.notes)
    assert r.contact_pairs(r.default_configuration()) == []


def test_panda_through_package_dirs_and_not_without(no_pip_prefix):
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(panda_urdf(), joints=PANDA_JOINTS)
    _one_line(e, 'panda.urdf', "link 'panda_link0'", 'package://example-robot-data/',
              'not found', 'AMENT_PREFIX_PATH')
    r = Robot.from_file(panda_urdf(), joints=PANDA_JOINTS,
                        package_dirs=[str(cmeel_prefix() / 'share')])
    assert r.n == 7 and len(r.bodies) > 7


def test_ur5_as_shipped_with_its_xml_declaration():
    text = ur5_urdf().read_text()
    assert text.startswith('<?xml version="1.0" encoding="utf-8"?>')
    r = Robot.from_file(ur5_urdf())
    assert r.joint_names == UR5_JOINTS
    assert r.srdf_source.endswith('ur_description/srdf/ur5.srdf')  # by robot name
    # The same robot as a string (robot_description) still carrying its declaration.
    s = Robot(text, source='<robot_description>', package_dirs=[str(cmeel_prefix() / 'share')])
    assert s.joint_names == UR5_JOINTS and s.name == 'ur5'
    q = np.array([0.3, -1.0, 1.2, -0.5, 0.7, 0.1])
    np.testing.assert_allclose(s.frame_placement(q, 'ee_link').translation,
                               r.frame_placement(q, 'ee_link').translation, atol=1e-12)


def test_mimic_joint_is_not_a_command():
    r = Robot.from_file(panda_urdf())
    assert 'panda_finger_joint1' in r.joint_names
    assert 'panda_finger_joint2' not in r.joint_names  # mimics finger_joint1
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(panda_urdf(), joints=PANDA_JOINTS + ['panda_finger_joint2'])
    _one_line(e, 'panda_finger_joint2', 'not a movable joint')


ARM = """<?xml version="1.0" encoding="utf-8"?>
<!-- two links, one mesh by file:// and one by a relative path -->
<robot name="meshy">
  <link name="base"><collision><geometry><mesh filename="file://{abs}"/></geometry></collision></link>
  <link name="arm"><collision><geometry><mesh filename="meshes/part.stl"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
</robot>
"""


def test_file_uri_and_relative_mesh(tmp_path):
    stl = panda_urdf().parent.parent / 'meshes' / 'collision' / 'link1.stl'
    (tmp_path / 'meshes').mkdir()
    shutil.copy(stl, tmp_path / 'meshes' / 'part.stl')
    shutil.copy(stl, tmp_path / 'base.stl')
    path = tmp_path / 'meshy.urdf'
    path.write_text(ARM.format(abs=tmp_path / 'base.stl'))
    r = Robot.from_file(path, collision_geometry='mesh')
    assert r.joint_names == ['j1'] and {b.link for b in r.bodies} == {'base', 'arm'}
    (tmp_path / 'meshes' / 'part.stl').unlink()
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(path)
    _one_line(e, str(path), "link 'arm'", "'meshes/part.stl' not found")


@pytest.mark.parametrize('broken,words', [
    (lambda x: x.replace('<limit effort="87.0" lower="-2.8973" upper="2.8973" velocity="2.175"/>',
                         '', 1), ["joint 'panda_joint1'", 'no position limit']),
    (lambda x: x.replace('</robot>', '<joint name="bad" type="fixed"><parent link="panda_link7"/>'
                                     '</joint></robot>'), ["joint 'bad'", 'no <child']),
    (lambda x: x.replace('xyz="0 0 0.333"', 'xyz="0 0 O.333"', 1),
     ["joint 'panda_joint1'", 'origin xyz', 'not numeric']),
    (lambda x: x.replace('<link name="panda_link3">', '<link name="panda_link3"', 1),
     ['malformed', 'line']),
], ids=['no-limit', 'joint-without-child', 'not-a-number', 'malformed'])
def test_broken_urdf_is_one_line_naming_file_and_element(tmp_path, broken, words):
    xml = panda_urdf().read_text()
    bad = broken(xml)
    assert bad != xml
    path = tmp_path / 'panda_broken.urdf'
    path.write_text(bad)
    with pytest.raises(RobotLoadError) as e:
        Robot.from_file(path, joints=PANDA_JOINTS)
    _one_line(e, 'panda_broken.urdf', *words)
