"""filter_node and mock_arm on a vendor arm (example-robot-data's Panda) as
real processes: the robot from the robot_description parameter (package://
meshes found through AMENT_PREFIX_PATH) and from the robot_description /
robot_description_semantic topics (transient local, as robot_state_publisher
and MoveIt publish them), published before or after the node starts."""
import os

import numpy as np
import yaml
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from arms import PANDA_JOINTS, cmeel_prefix, panda_urdf
from cbf_filter.nodes.robot_source import DESCRIPTION_QOS
from rosproc import start_node, stop_node
from test_nodes import Probe, ros  # noqa: F401 (ros: the probe node fixture)

PANDA_Q = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]
JOINTS_ARG = ['-p', 'joints:=[' + ','.join(PANDA_JOINTS) + ']']
START = 60.0  # s: a process start under a loaded machine, not a timing claim


def _log(p) -> str:
    return p.log.read_text()


def _publish_description(node, ns: str, srdf: bool):
    pubs = [node.create_publisher(String, f'{ns}/robot_description', DESCRIPTION_QOS)]
    pubs[0].publish(String(data=panda_urdf().read_text()))
    if srdf:
        pubs.append(node.create_publisher(String, f'{ns}/robot_description_semantic',
                                          DESCRIPTION_QOS))
        pubs[1].publish(String(data=(panda_urdf().parent.parent / 'srdf' / 'panda.srdf')
                               .read_text()))
    return pubs  # keep them alive: transient local keeps the last message per publisher


def test_robot_description_parameter_with_package_uris(ros, tmp_path):  # noqa: F811
    """The case that did not start before: the URDF string names its meshes
    by package://example-robot-data/..., found through AMENT_PREFIX_PATH."""
    params = tmp_path / 'panda.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'robot_description': panda_urdf().read_text(), 'joints': PANDA_JOINTS}}}))
    probe = Probe(*ros, ns='/pa')
    probe.q, probe.u = probe.joint_state(PANDA_Q, PANDA_JOINTS), np.full(7, 0.1)
    prefix = os.pathsep.join(filter(None, [str(cmeel_prefix()),
                                           os.environ.get('AMENT_PREFIX_PATH')]))
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/pa', '--params-file', str(params),
                   gen3=False, env={'AMENT_PREFIX_PATH': prefix})
    try:
        assert probe.wait(lambda: probe.cmds or p.poll() is not None, START), _log(p)
        assert probe.wait_cmd(lambda c: np.allclose(c, probe.u), 5.0), _log(p)
    finally:
        assert stop_node(p) == 0
    log = _log(p)
    assert "robot 'panda' from <robot_description>: 7 joints" in log, log
    assert 'SRDF none' in log and 'Traceback' not in log


def _contact_configuration():
    """A Panda pose with two links in contact that no SRDF-less rule excludes."""
    from cbf_filter.core.robot.model import Robot
    robot = Robot.from_file(panda_urdf(), joints=PANDA_JOINTS, srdf_path='')
    rng = np.random.default_rng(3)
    for _ in range(2000):
        q = robot.lower + (robot.upper - robot.lower) * rng.random(robot.n)
        if robot.contact_pairs(q):
            return q
    raise AssertionError('no self-contact configuration found')


def test_topic_published_after_the_node_starts(ros, tmp_path):  # noqa: F811
    """Waiting diagnostic and no command before the URDF; no SRDF within
    semantic_timeout: the adjacency rule, logged; a pose in self-contact at
    the first joint state is reported at WARN."""
    probe = Probe(*ros, ns='/tp')
    probe.q = probe.joint_state(_contact_configuration(), PANDA_JOINTS)
    probe.u = np.zeros(7)
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/tp', *JOINTS_ARG,
                   '-p', 'semantic_timeout:=0.5', gen3=False)
    try:
        assert probe.wait(lambda: probe.diag or p.poll() is not None, START), _log(p)
        msg = probe.diag[-1].message
        assert msg.startswith('waiting:') and '/tp/robot_description' in msg, msg
        probe.spin(1.0)
        assert probe.cmds == [] and probe.status == [], 'commanded before it had the robot'
        # A broken URDF: one ERROR line, an ERROR diagnostic, and still waiting.
        bad = probe.node.create_publisher(String, '/tp/robot_description', DESCRIPTION_QOS)
        bad.publish(String(data="<robot name='x'><link name='a'></robot>"))
        assert probe.wait(lambda: 'cannot be used' in probe.diag[-1].message, START), _log(p)
        assert probe.diag[-1].level == b'\x02' and 'malformed' in probe.diag[-1].message
        probe.node.destroy_publisher(bad)
        pubs = _publish_description(probe.node, '/tp', srdf=False)
        assert probe.wait(lambda: probe.cmds, START), _log(p)
        assert probe.wait(lambda: 'in contact at the first joint state' in _log(p), 5.0), _log(p)
    finally:
        assert stop_node(p) == 0
    del pubs
    log = _log(p)
    assert 'no SRDF on /tp/robot_description_semantic within semantic_timeout 0.5 s' in log
    assert len([ln for ln in log.splitlines() if 'ERROR' in ln and 'cannot be used' in ln]) == 1
    assert "robot 'panda' from topic /tp/robot_description" in log
    warn = [ln for ln in log.splitlines() if 'touch at the default pose' in ln]
    assert warn and all('WARN' in ln for ln in warn), log
    assert 'Traceback' not in log


def test_topic_published_before_mock_arm_and_filter_start(ros, tmp_path):  # noqa: F811
    """Latched URDF and SRDF first: a late subscriber gets both; mock_arm
    publishes the Panda's joint_states and the filter filters them."""
    node, _ = ros
    pubs = _publish_description(node, '/tc', srdf=True)
    states = []
    node.create_subscription(JointState, '/tc/joint_states', states.append, 10)
    probe = Probe(*ros, ns='/tc')
    probe.u = np.full(7, 0.05)
    arm = start_node(tmp_path, 'mock_arm', '-r', '__ns:=/tc', *JOINTS_ARG,
                     '-p', f'initial_positions:={PANDA_Q}', gen3=False)
    filt = start_node(tmp_path, 'filter_node', '-r', '__ns:=/tc', *JOINTS_ARG, gen3=False)
    try:
        assert probe.wait(lambda: states and probe.cmds, START), _log(arm) + _log(filt)
        assert list(states[-1].name) == PANDA_JOINTS
        assert probe.wait_cmd(lambda c: np.all(np.isfinite(c)), 5.0)
    finally:
        codes = stop_node(filt), stop_node(arm)
    del pubs
    assert codes == (0, 0), _log(arm) + _log(filt)
    log = _log(filt)
    assert 'SRDF topic /tc/robot_description_semantic' in log, log
    assert 'not checked for self-collision' not in log  # the SRDF, not the fallback rule
    assert 'Traceback' not in log + _log(arm)


def test_ur5_as_shipped_from_a_package_uri(ros, tmp_path):  # noqa: F811
    """UR5's URDF as shipped (an XML declaration with an encoding, xacro
    output) named by a package:// URI that only the ament index resolves,
    its SRDF found in ../srdf/ under the robot's name (ur5.srdf beside
    urdf/ur5_robot.urdf); mock_arm and filter_node run it."""
    from arms import UR5_JOINTS, ur5_urdf
    assert ur5_urdf().read_text().startswith('<?xml version="1.0" encoding="utf-8"?>')
    uri = 'package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf'
    env = {'AMENT_PREFIX_PATH': os.pathsep.join(filter(None, [
        str(cmeel_prefix()), os.environ.get('AMENT_PREFIX_PATH')]))}
    args = ['-r', '__ns:=/u5', '-p', f'urdf_path:={uri}',
            '-p', 'joints:=[' + ','.join(UR5_JOINTS) + ']']
    node, _ = ros
    states = []
    node.create_subscription(JointState, '/u5/joint_states', states.append, 10)
    probe = Probe(*ros, ns='/u5')
    probe.u = np.full(6, 0.05)
    q0 = [0.0, -1.3, 1.6, -1.9, -1.57, 0.0]
    arm = start_node(tmp_path, 'mock_arm', *args, '-p', f'initial_positions:={q0}',
                     gen3=False, env=env)
    filt = start_node(tmp_path, 'filter_node', *args, gen3=False, env=env)
    try:
        assert probe.wait(lambda: states and probe.cmds or filt.poll() is not None, START), \
            _log(arm) + _log(filt)
        assert list(states[-1].name) == UR5_JOINTS
        assert probe.wait_cmd(lambda c: np.allclose(c, probe.u), 5.0), _log(filt)
    finally:
        codes = stop_node(filt), stop_node(arm)
    assert codes == (0, 0), _log(arm) + _log(filt)
    log = _log(filt)
    assert "robot 'ur5'" in log and '6 joints' in log, log
    assert 'srdf/ur5.srdf' in log, log
    assert 'not checked for self-collision' not in log  # the SRDF, not the fallback rule
    assert 'Traceback' not in log + _log(arm)
