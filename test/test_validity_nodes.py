"""The command's validity and the tick's deadline, through a real filter_node.

The test process plays planner and arm: it publishes ``joint_states`` and a
nominal (a JointTrajectory, as MoveIt Servo sends it, or a Float64MultiArray)
and reads ``~/filtered_trajectory``, ``~/filtered_command`` and ``~/status``.
"""
import signal
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cbf_filter.core.filter.command import hermite_sample
from cbf_filter.nodes.command_msgs import command_expiry, trajectory_arrays
from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.status import STATUS_FIELDS
from rosproc import InputLoop, probe_node, start_node, stop_node

JOINTS = [f'joint_{i}' for i in range(1, 8)]
Q = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
BALL_SCENE = """name: near
frame: base_link
obstacles:
  - name: ball
    shape: sphere
    radius: 0.05
    position: [0.405, -0.169, 0.512]
"""


class Loop(InputLoop):
    """Publishes ``joint_states`` and a nominal at 100 Hz, collects the outputs."""

    def __init__(self, node, ex, nominal) -> None:
        super().__init__(node, ex)
        self.nominal = nominal
        self.pub_q = node.create_publisher(JointState, '/joint_states', 10)
        self.pub_u = node.create_publisher(type(nominal), '/filter_node/' + (
            'nominal_trajectory' if isinstance(nominal, JointTrajectory) else 'nominal_command'), 10)
        self.trajs, self.cmds, self.status = [], [], []
        node.create_subscription(JointTrajectory, '/filter_node/filtered_trajectory',
                                 lambda m: self.trajs.append((time.monotonic(), m)), 50)
        node.create_subscription(Float64MultiArray, '/filter_node/filtered_command',
                                 lambda m: self.cmds.append(m), 50)
        node.create_subscription(Float64MultiArray, '/filter_node/status',
                                 lambda m: self.status.append(np.array(m.data)), 50)

    def publish_inputs(self) -> None:
        self.pub_q.publish(JointState(name=JOINTS, position=Q))
        self.pub_u.publish(self.nominal)


def _servo_like(u_by_joint: dict) -> JointTrajectory:
    """Joint order reversed, zero stamp ("now"), velocities only, like Servo's
    publish_joint_velocities output."""
    names = list(reversed(JOINTS))
    pts = [JointTrajectoryPoint(velocities=[u_by_joint[j] for j in names],
                                time_from_start=Duration(sec=0, nanosec=int(t * 1e9)))
           for t in (0.0, 0.5)]
    return JointTrajectory(joint_names=names, points=pts)


@pytest.fixture(scope='module')
def ros():
    with probe_node('test_validity_probe') as probe:
        yield probe


def test_trajectory_nominal_by_name_and_a_trajectory_out_that_ends_at_rest(ros, tmp_path):
    """No obstacles: the command is the nominal (mapped by name); the output
    trajectory starts at the state, holds the command and is at rest at the
    horizon T (travel u·T, at rest at T + period/2); the velocity array
    expires at T. After SIGKILL of
    the filter no newer trajectory comes, and the last one is at rest by its
    end: a trajectory controller stops the arm with no watchdog."""
    u = {j: 0.05 * (i + 1) for i, j in enumerate(JOINTS)}
    loop = Loop(*ros, _servo_like(u))
    p = start_node(tmp_path, 'filter_node', '-p', 'command_validity:=0.04')
    try:
        assert loop.wait(lambda: len(loop.trajs) > 20, 30.0), p.log.read_text()
        _, traj = loop.trajs[-1]
        start, times, pos, vel = trajectory_arrays(traj, JOINTS)
        assert list(traj.joint_names) == JOINTS
        assert times[-1] == pytest.approx(0.045) and not np.any(vel[-1])  # T + period/2
        assert np.allclose(vel[0], [u[j] for j in JOINTS])
        # The state predicted for the start: the held measurement Q plus what
        # the trajectories sent move it by since its stamp (at most its age,
        # max_state_age 50 ms, plus D = two periods, at the nominal).
        reach = np.abs([u[j] for j in JOINTS]) * (0.05 + 0.02) + 1e-9
        assert np.all(np.abs(pos[0] - np.array(Q)) <= reach), pos[0] - np.array(Q)
        # The velocity array of the same tick expires at its state's stamp + T:
        # the newest array may come before or after the newest trajectory, so
        # it is paired with the trajectory that starts at that stamp.
        expiry = command_expiry(loop.cmds[-1])
        assert expiry is not None
        starts = [trajectory_arrays(tr, JOINTS)[0] for _, tr in loop.trajs[-10:]]
        assert min(abs(expiry - 0.04e9 - s) for s in starts) < 1e6, (expiry, starts)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        loop.wait(lambda: False, 0.3)  # what was on its way before the kill arrives
        n = len(loop.trajs)
        loop.wait(lambda: False, 0.3)
        assert len(loop.trajs) == n  # nothing newer
        _, last = loop.trajs[-1]
        _, times, pos, vel = trajectory_arrays(last, JOINTS)
        assert not np.any(hermite_sample(times, pos, vel, times[-1] + 1e-3)[1])
    finally:
        stop_node(p)


def test_a_tick_over_budget_answers_on_time_and_keeps_the_step_clear(ros, tmp_path):
    """tick_budget 0.01 (0.1 ms): every tick that needs samples runs out of
    time and answers with the deadline command, counted in ~/status, and the
    command's whole step keeps the
    margin (exact distances, in this process)."""
    from cbf_filter.core.distance.model import DistanceModel
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.filter.safety_filter import obstacle_geometries
    from cbf_filter.core.obstacles.scene import load_scene
    scene_file = tmp_path / 'near.yaml'
    scene_file.write_text(BALL_SCENE)
    robot = Robot.from_file(default_urdf())
    truth = DistanceModel(robot, obstacle_geometries(load_scene(scene_file)))
    q = np.array(Q)
    toward = 0.5 * robot.velocity * np.array([1, 1, 0, 1, 0, 0, 0])  # toward the ball
    loop = Loop(*ros, Float64MultiArray(data=toward.tolist()))
    p = start_node(tmp_path, 'filter_node', '-p', f'scene_file:={scene_file}',
                   '-p', 'tick_budget:=0.01', '-p', 'command_validity:=0.03')
    dl = STATE_CODES['deadline']
    try:
        assert loop.wait(lambda: sum(s[COL['state']] == dl for s in loop.status) > 20, 30.0), \
            p.log.read_text()
        rows = [s for s in loop.status if s[COL['state']] == dl]
        assert rows[-1][COL['deadlines']] >= len(rows)
        for m in loop.cmds[-10:]:
            uu = np.array(m.data)
            hs = [truth.h(q + uu * 0.03 * a) for a in np.linspace(0, 1, 7)]
            assert min(hs) >= 0.003 - 1e-6 or not np.any(uu)
        assert 'deadline' in p.log.read_text()  # the reason is in the log
    finally:
        stop_node(p)


def test_a_tick_past_its_start_sends_zero(ros, tmp_path):
    """rate_hz 1000: a trajectory starts D = start_delay = 2 ms after its
    tick, and a tick that builds a barrier near the ball from 4 000 samples
    (command_validity 0.2 s: the step reaches it; no deadline: tick_budget 0)
    takes longer than that (with the default N = 368 at 500 Hz, D = 4 ms, a
    fast machine with a real-time thread built most barriers in time). Such a
    tick is ``late``: its command is zero (the status row's correction is the
    whole nominal), its trajectory is at rest, and the log says why."""
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    scene_file = tmp_path / 'near.yaml'
    scene_file.write_text(BALL_SCENE)
    toward = 0.5 * Robot.from_file(default_urdf()).velocity * np.array([1, 1, 0, 1, 0, 0, 0])
    loop = Loop(*ros, Float64MultiArray(data=toward.tolist()))
    p = start_node(tmp_path, 'filter_node', '-p', f'scene_file:={scene_file}',
                   '-p', 'rate_hz:=1000.0', '-p', 'samples:=4000', '-p', 'tick_budget:=0.0',
                   '-p', 'command_validity:=0.2')
    late = STATE_CODES['late']
    try:
        assert loop.wait(lambda: sum(s[COL['state']] == late for s in loop.status) > 5, 30.0), \
            p.log.read_text()[-3000:]
        rows = [s for s in loop.status if s[COL['state']] == late]
        np.testing.assert_allclose([r[COL['correction']] for r in rows], np.linalg.norm(toward),
                                   rtol=1e-9)
        at_rest = [m for _, m in loop.trajs
                   if all(not any(pt.velocities) for pt in m.points)]
        assert at_rest and all(np.allclose(pt.positions, m.points[0].positions)
                               for m in at_rest for pt in m.points)
        assert 'past its start (start_delay 2 ms): zero' in p.log.read_text()
    finally:
        assert stop_node(p) == 0


@pytest.mark.loaded  # its busy processes are the condition: `make test` runs it alone
def test_loaded_closed_loop_never_touches(tmp_path):
    """mock_arm -> filter_node -> waypoint_follower (the demo, trajectory route)
    with two busy processes on the two cores for the whole run: ticks run
    late and out of time, and the true clearance from joint_states (exact
    meshes, in this process) never goes below zero. Reaching the goal is not
    asserted: on a loaded machine a late tick costs motion."""
    from test_nodes import SCENE as BALL_LOOP
    from cbf_filter.tools.demo import run, summary
    from cbf_filter.tools.load import busy_load
    scene = tmp_path / 'ball.yaml'
    scene.write_text(BALL_LOOP)
    with busy_load(2):
        r = run(str(scene), 'sampled_cbf', 15.0, tmp_path / 'loaded', progress=False)
    assert not r.error, summary(r)
    assert r.ticks > 100, summary(r)
    assert r.min_clearance_mm > 0.0, summary(r)
