"""cbf-filter srdf: the MoveIt Setup Assistant's collision matrix."""
import xml.etree.ElementTree as ET

import pytest

from arms import PANDA_JOINTS, panda_urdf
from cbf_filter.tools import cli
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.robot.srdf import compute_matrix

# base (sphere at the origin) - j1 - mid (far sphere, adjacent to base) - j2 - tip (a
# sphere 0.15 m out from j2's axis at x = 0.3: it reaches the base only for |q2| > 2.5
# rad, i.e. in ~17 % of the samples over [-3, 3]); mid and tip are never in contact.
TOY = """<robot name="toy">
  <link name="base"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <link name="mid"><collision><origin xyz="0 0 5"/><geometry><sphere radius="0.1"/></geometry>
  </collision></link>
  <link name="tip"><collision><origin xyz="0.15 0 0"/><geometry><sphere radius="0.1"/>
  </geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="mid"/><axis xyz="0 0 1"/>
    <limit lower="-0.01" upper="0.01" velocity="1" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="mid"/><child link="tip"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
</robot>"""


def _pairs(srdf: str) -> dict:
    root = ET.fromstring(srdf)
    return {tuple(sorted((e.get('link1'), e.get('link2')))): e.get('reason')
            for e in root.iter('disable_collisions')}


def test_rules_on_a_toy_arm():
    robot = Robot(TOY, source='toy')
    m = compute_matrix(robot, samples=600, seed=1)
    assert m.disabled == {('base', 'mid'): 'Adjacent', ('mid', 'tip'): 'Adjacent'}
    assert 0.1 < m.counts[('base', 'tip')] / 600 < 0.25  # sometimes: checked
    assert m.checked == [('base', 'tip')]
    assert compute_matrix(robot, samples=600, seed=1, always_fraction=0.1).disabled[
        ('base', 'tip')] == 'Always'
    toy2 = Robot(TOY.replace('<origin xyz="0.3 0 0"/>', '<origin xyz="0.6 0 0"/>'), source='t')
    assert compute_matrix(toy2, samples=200).checked == [('base', 'tip')]  # never, not asked
    assert compute_matrix(toy2, samples=200, never=True).disabled[('base', 'tip')] == 'Never'


def test_panda_srdf_matches_the_setup_assistant_and_frees_the_default_pose(tmp_path, capsys):
    out = tmp_path / 'panda.srdf'
    assert cli.main(['srdf', str(panda_urdf()), '--samples', '200', '--out', str(out)]) == 0
    assert 'panda: 11 links' in capsys.readouterr().err
    text = out.read_text()
    assert ET.fromstring(text).get('name') == 'panda'
    mine = _pairs(text)
    shipped = _pairs((panda_urdf().parent.parent / 'srdf' / 'panda.srdf').read_text())
    for reason in ('Adjacent', 'Default'):
        assert {p for p, r in mine.items() if r == reason} == \
            {p for p, r in shipped.items() if r == reason}, reason
    assert 'Never' not in mine.values()  # opt-in only
    robot = Robot.from_file(panda_urdf(), joints=PANDA_JOINTS, srdf_path=out)
    assert robot.self_pairs and robot.contact_pairs(robot.default_configuration()) == []


def test_never_help_says_the_risk(capsys):
    with pytest.raises(SystemExit):
        cli.main(['srdf', '--help'])
    help_text = ' '.join(capsys.readouterr().out.split())
    assert '--never' in help_text and 'RISK' in help_text and 'never checked' in help_text


def test_gen3_matrix_is_the_bundled_srdf():
    from cbf_filter.core.paths import default_urdf
    robot = Robot.from_file(default_urdf(), srdf_path='')
    bundled = _pairs(default_urdf().with_suffix('.srdf').read_text())
    assert compute_matrix(robot, samples=100).disabled == bundled
