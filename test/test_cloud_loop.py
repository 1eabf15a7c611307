"""The whole loop with a depth camera, as real processes: mock_camera (whose
scene has a ball the filter's scene does not) -> filter_node (cloud_topic,
no scene obstacles) -> mock_arm, the test's nominal driving the bracelet
into the ball. The true clearance comes from the exact geometry (the ball
and the arm's collision bodies at mock_arm's joint states): with the cloud
it stays >= 0 and the arm stops in front of the ball, with the cloud
preprocessed in a child process (the default) or in a thread; without the
cloud topic the same run goes into the ball.
"""

import functools
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from rosproc import start_node, stop_node
from test_nodes import GOAL, JOINTS, START, Probe, ros  # noqa: F401 (ros: the probe fixture)

BALL, RADIUS = np.array([0.405, -0.169, 0.512]), 0.06  # on the bracelet's straight path
# Below and in front of the gap the bracelet closes (it comes from +y, under the
# ball's centre): the camera sees the ball's face the arm approaches.
EYE, TARGET = [1.2, 0.0, 0.2], [0.42, -0.13, 0.47]
CAMERA = ['-p', f'camera_position:={EYE}', '-p', f'camera_target:={TARGET}']
SCENE = f"""name: camera_ball
frame: base_link
joints: {JOINTS}
start: {START}
waypoints:
  - {GOAL}
obstacles:
  - name: ball
    shape: sphere
    radius: {RADIUS}
    position: {BALL.tolist()}
"""
DRIVE = 9.0  # s of nominal motion: the straight line START -> GOAL takes ~8 s (then it pushes)
BLIND_CAP = 60.0  # s: the blind drive's bound (it ends when the arm is in the ball)


class Every:
    """``pred``, evaluated at most every ``period`` s (False in between)."""

    def __init__(self, period: float, pred) -> None:
        self.period, self.pred, self.next = period, pred, 0.0

    def __call__(self) -> bool:
        now = time.monotonic()
        if now < self.next:
            return False
        self.next = now + self.period
        return bool(self.pred())
BOOT = 90.0   # s: three processes starting on a loaded machine, not a timing claim


@functools.cache
def _arm():
    from cbf_filter.core.obstacles.cloud.arm import ArmBodies
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    return ArmBodies(Robot.from_file(default_urdf()))


def clearance(qs: np.ndarray) -> np.ndarray:
    """Exact distance between the arm's collision bodies and the ball, per row of ``qs``."""
    arm = _arm()
    out = []
    for q in qs:
        R, t = arm.placements(np.asarray(q, dtype=float))
        out.append(min(float(s.sdf(((BALL - t[b]) @ R[b])[None])[0])
                       for b, s in enumerate(arm.shapes)) - RADIUS)
    return np.array(out)


def drive(ros, tmp_path, ns: str, with_cloud: bool,  # noqa: F811
          mode: str = 'process', speed: float = 0.0) -> tuple[np.ndarray, str]:
    """One run; returns the joint states mock_arm published while driven, and the filter log."""
    node, ex = ros
    states = []
    node.create_subscription(JointState, f'{ns}/joint_states',
                             lambda m: states.append(np.array(m.position)), 100)
    probe = Probe(node, ex, ns=ns)
    scene = tmp_path / 'camera_ball.yaml'
    scene.write_text(SCENE)
    cloud = ['-p', f'cloud_topic:={ns}/points', '-p', 'cloud_frame:=camera_optical_frame',
             '-p', f'camera_position:={EYE}', '-p', f'cloud_preprocess:={mode}',
             # the ball stands still and this test is about the cloud's path: its
             # speed is 0, said explicitly (the default, 1.6 m/s, is for people)
             '-p', f'max_obstacle_speed:={speed}']
    procs = [start_node(tmp_path, 'mock_arm', '-r', f'__ns:={ns}', '-p',
                        f'initial_positions:={START}', '-r',
                        f'/joint_trajectory_controller/joint_trajectory:={ns}/filter_node/'
                        'filtered_trajectory', tag=ns[1:])]
    if with_cloud:
        from scipy.spatial.transform import Rotation

        from cbf_filter.core.obstacles.cloud.camera import look_at
        R, _ = look_at(EYE, TARGET)  # the camera's pose, as tf2_echo gives it
        quat = Rotation.from_matrix(R).as_quat()  # (x, y, z, w)
        cloud += ['-p', f'camera_quaternion:={[float(v) for v in quat]}']
        procs.append(start_node(tmp_path, 'mock_camera', '-r', f'__ns:={ns}', '-p',
                                f'scene_file:={scene}', '-p', 'rate_hz:=15.0', *CAMERA,
                                tag=ns[1:]))
    filt = start_node(tmp_path, 'filter_node', '-r', f'__ns:={ns}',
                      *(cloud if with_cloud else []), tag=ns[1:])
    procs.append(filt)
    try:
        probe.u = np.zeros(7)  # (nothing is commanded before a nominal arrives)
        assert probe.wait(lambda: probe.cmds or filt.poll() is not None, BOOT), \
            filt.log.read_text()
        # the nominal: straight towards GOAL at a constant joint velocity
        probe.u = (np.array(GOAL) - np.array(START)) / 8.0
        if with_cloud:  # the filter holds the arm until the first cloud is accepted
            assert probe.wait(lambda: probe.status and probe.status[-1][0] in (0.0, 1.0), BOOT), \
                filt.log.read_text()[-3000:]
        k = len(states)
        if with_cloud:
            probe.spin(DRIVE)
        else:  # until it is in the ball: a loaded machine slows the arm (stale states stop it)
            probe.wait(Every(0.1, lambda: len(states) > k and clearance(states[-1:])[0] < 0.0),
                       BLIND_CAP)
        probe.u = np.zeros(7)
        probe.spin(0.3)
    finally:
        for p in procs:
            stop_node(p)
    return np.array(states[k:]), filt.log.read_text()


@pytest.mark.parametrize('with_cloud, mode', [(True, 'process'), (True, 'thread'),
                                              (False, 'process')],
                         ids=['cloud_process', 'cloud_thread', 'no_cloud'])
def test_the_camera_alone_keeps_the_arm_off_the_ball(ros, tmp_path, with_cloud, mode):  # noqa: F811
    ns = f'/loop_cloud_{mode}' if with_cloud else '/loop_blind'
    qs, log = drive(ros, tmp_path, ns, with_cloud, mode)
    assert len(qs) > 200, (len(qs), log[-2000:])
    d = clearance(qs)
    travel = np.abs(qs[-1] - np.array(START)).max()
    print(f"\n{f'with the cloud ({mode})' if with_cloud else 'without the cloud'}: true clearance min "
          f"{d.min() * 1e3:.1f} mm, end {d[-1] * 1e3:.1f} mm, travel {travel:.3f} rad")
    if with_cloud:
        assert d.min() >= 0.0, (d.min(), log[-3000:])
        assert d.min() < d[0] - 0.005, 'the arm never came closer: nothing was shown'
        assert np.abs(qs[-1] - np.array(GOAL)).max() > 0.05  # stopped short of the goal
    else:
        assert d.min() < 0.0, d.min()  # blind: the same drive goes into the ball
