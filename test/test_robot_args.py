"""Every tool takes the robot the same way: --urdf, --srdf, --package-path
(robot_args), with a scene's robot: field as the default."""
import pytest

from arms import UR5_JOINTS, cmeel_prefix, panda_urdf, ur5_urdf
from cbf_filter.tools import cli
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.tools.robot_args import RobotFiles
from cbf_filter.core.obstacles.scene import load_scene


@pytest.mark.parametrize('cmd', ['demo', 'bench', 'soak', 'refilter'])
def test_each_tool_has_the_robot_options(cmd, capsys):
    try:
        code = cli.main([cmd, '--help'])
    except SystemExit as e:  # argparse's own --help (soak returns its code instead)
        code = e.code
    assert code == 0
    out = capsys.readouterr().out
    for opt in ('--urdf', '--srdf', '--package-path'):
        assert opt in out, (cmd, opt)


def test_options_then_scene_robot_then_gen3():
    panda_scene = load_scene(scene_path('panda_block'))
    assert RobotFiles().paths()[0] == default_urdf()
    assert RobotFiles().paths(panda_scene)[0] == panda_urdf()
    uri = 'package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf'
    files = RobotFiles(uri, None, (str(cmeel_prefix() / 'share'),))
    assert files.paths(panda_scene) == (ur5_urdf(), None)  # the option wins, its SRDF found later
    robot = files.load()
    assert robot.joint_names == UR5_JOINTS and robot.srdf_source.endswith('ur5.srdf')
    params = files.node_params(robot)
    assert params['urdf_path'] == str(ur5_urdf()) and params['srdf_path'] == robot.srdf_source
    assert params['joints'] == '[' + ','.join(UR5_JOINTS) + ']'
    assert params['package_path'] == f"['{cmeel_prefix() / 'share'}']"


def test_soak_runs_another_arm(tmp_path, capsys):
    scene = tmp_path / 'ur5.yaml'
    scene.write_text(f"""name: ur5_free
frame: base_link
joints: {UR5_JOINTS}
start: [0.0, -1.2, 1.2, -1.5, -1.5, 0.0]
waypoints:
  - [0.5, -1.0, 1.0, -1.5, -1.5, 0.0]
obstacles:
  - name: ball
    shape: sphere
    radius: 0.05
    position: [0.6, 0.4, 0.6]
""")
    code = cli.main(['soak', '--scene', str(scene), '--urdf', str(ur5_urdf()), '--ticks', '60',
                     '--no-progress', '--reshuffle', '0'])
    out = capsys.readouterr()
    assert code == 0, out.out + out.err
    assert 'result: OK' in out.out
