"""The ROS 2 nodes as real processes over real DDS (isolated domain, loopback).

The test process plays planner and arm: it publishes ``joint_states`` and the
nominal command, watches ``filtered_command``, ``~/status`` and
``/diagnostics``, and sets parameters through the node's parameter service.
Every wait is bounded.
"""
import math
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.status import STATUS_FIELDS
from rosproc import BOOT, EVENTUALLY, InputLoop, probe_node, sphere_marker, start_node, stop_node

JOINTS = [f'joint_{i}' for i in range(1, 8)]
START = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
GOAL = [0.8, 0.40, 3.14, -2.00, 0.0, 0.90, 1.57]
BALL = [0.405, -0.169, 0.512]  # on the bracelet's straight path: nominal penetrates ~20 mm
SCENE = f"""name: ball
frame: base_link
joints: {JOINTS}
start: {START}
waypoints:
  - {GOAL}
goal_tolerance: 0.02
time_limit: 20.0
obstacles:
  - name: ball
    shape: sphere
    radius: 0.05
    position: {BALL}
"""
COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
TIMEOUT = 0.1  # command_timeout (default)
RATE = 100.0


# ---------------------------------------------------------------- helpers
class Probe(InputLoop):
    """Publishes the inputs of one filter (namespace ``ns``) at 100 Hz while spinning."""

    def __init__(self, node, executor, ns: str = '') -> None:
        super().__init__(node, executor)
        self.ns = ns
        self.pub_q = node.create_publisher(JointState, f'{ns}/joint_states', 10)
        self.pub_u = node.create_publisher(Float64MultiArray, f'{ns}/filter_node/nominal_command',
                                           10)
        self.pub_obs = node.create_publisher(MarkerArray, f'{ns}/obstacles', 10)
        self.cmds, self.status, self.diag = [], [], []
        node.create_subscription(Float64MultiArray, f'{ns}/filter_node/filtered_command',
                                 lambda m: self.cmds.append((time.monotonic(), np.array(m.data))),
                                 50)
        node.create_subscription(Float64MultiArray, f'{ns}/filter_node/status',
                                 lambda m: self.status.append(np.array(m.data)), 50)
        name = f'{ns}/filter_node: safety filter'
        node.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: self.diag.extend(s for s in m.status if s.name == name), 50)
        self.params = node.create_client(SetParameters, f'{ns}/filter_node/set_parameters')
        self.q, self.u = None, None  # what is published (None: nothing)
        self.t_last_u = self.t_last_q = None

    def joint_state(self, q, names=JOINTS):
        return JointState(name=list(names), position=[float(v) for v in q])

    def publish_inputs(self) -> None:
        if self.q is not None:
            self.pub_q.publish(self.q)
            self.t_last_q = time.monotonic()
        if self.u is not None:
            self.pub_u.publish(Float64MultiArray(data=[float(v) for v in self.u]))
            self.t_last_u = time.monotonic()

    def last_cmd(self):
        return self.cmds[-1][1] if self.cmds else None

    def wait_cmd(self, pred, timeout: float = 3.0) -> bool:
        """Wait for a command published after now that satisfies ``pred``."""
        k = len(self.cmds)
        return self.wait(lambda: len(self.cmds) > k and pred(self.cmds[-1][1]), timeout)


def marker(mid, scale=(0.1, 0.1, 0.1), pos=BALL, frame='base_link', action=Marker.ADD,
           mtype=Marker.SPHERE, ns='test'):
    return MarkerArray(markers=[sphere_marker(mid, pos, scale, frame, action, mtype, ns)])


def is_zero(u):
    return u is not None and np.all(u == 0.0)


@pytest.fixture(scope='module')
def ros():
    with probe_node('test_nodes_probe') as probe:
        yield probe


@pytest.fixture(scope='module')
def scene_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp('scene') / 'ball.yaml'
    p.write_text(SCENE)
    return p


@pytest.fixture(scope='module')
def near_ball():
    """A configuration just before the ball and the follower's command there,
    found offline with the core: the ball must change this command."""
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
    from cbf_filter.core.obstacles.scene import scene_from_dict

    import yaml
    robot = Robot.from_file(default_urdf())
    f = SafetyFilter(robot, scene_from_dict(yaml.safe_load(SCENE)), FilterConfig())
    q, w, vmax = np.array(START), np.array(GOAL), 0.5 * robot.velocity
    for _ in range(1000):
        u = w - q
        u = u / max(1.0, np.max(np.abs(u) / vmax))
        r = f.step(q, u)
        if np.linalg.norm(r.u - u) > 0.2:
            return q, u
        q = q + r.u / RATE
    raise AssertionError('the offline filter never corrected the nominal')


# ------------------------------------------------------------------ tests
def test_nothing_before_inputs_stale_and_clean_shutdown(ros, tmp_path):
    """No command before both inputs; stale command or state -> zero within two
    ticks after the timeout, with the reason in diagnostics; SIGINT -> exit 0."""
    probe = Probe(*ros, ns='/fresh')
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/fresh')
    try:
        probe.q = probe.joint_state(START)
        assert probe.wait(lambda: probe.diag, BOOT), 'filter_node did not come up'
        assert 'waiting' in probe.diag[-1].message
        probe.spin(1.0)
        assert probe.cmds == [] and probe.status == [], 'published before a nominal command'
        u = np.full(7, 0.2)
        probe.u = u
        assert probe.wait_cmd(lambda c: np.allclose(c, u), 5.0)
        # stale nominal command
        probe.u = None
        t_last = probe.t_last_u
        assert probe.wait(lambda: is_zero(probe.last_cmd()), EVENTUALLY)
        t_zero = next(t for t, c in probe.cmds if t > t_last and is_zero(c))
        assert t_zero - t_last < TIMEOUT + 2 / RATE + 0.08, t_zero - t_last
        assert probe.wait(lambda: 'nominal command is' in probe.diag[-1].message, EVENTUALLY)
        assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['stale'], EVENTUALLY)
        # recovery, then a stale joint state
        probe.u = u
        assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY)
        probe.q = None
        t_last = probe.t_last_q
        assert probe.wait(lambda: is_zero(probe.last_cmd()), EVENTUALLY)
        t_zero = next(t for t, c in probe.cmds if t > t_last and is_zero(c))
        assert t_zero - t_last < TIMEOUT + 2 / RATE + 0.08, t_zero - t_last
        assert probe.wait(lambda: 'joint state is' in probe.diag[-1].message, EVENTUALLY)
    finally:
        t0 = time.monotonic()
        rc = stop_node(p)
    assert rc == 0 and time.monotonic() - t0 < 5.0
    log = p.log.read_text()
    assert 'Traceback' not in log, log


@pytest.fixture(scope='module')
def filt(ros, tmp_path_factory):
    """One filter_node (no static obstacles) shared by the input tests.
    test_runtime_parameters loosens it again (and switches to passthrough):
    both need their start-up flags."""
    tmp = tmp_path_factory.mktemp('filter')
    p = start_node(tmp, 'filter_node', '-p', 'allow_runtime_relaxation:=true', '-p',
                   'allow_passthrough:=true')
    probe = Probe(*ros)
    probe.q = probe.joint_state(START)
    probe.u = np.full(7, 0.2)
    assert probe.wait(lambda: probe.cmds, BOOT), 'filter_node did not come up'
    yield probe, p
    assert stop_node(p) == 0
    assert 'Traceback' not in p.log.read_text()


def _log_has(p, text: str, timeout: float, probe) -> bool:
    return probe.wait(lambda: text in p.log.read_text(), timeout)


BAD_INPUTS = [
    ('nan command', 'u', np.array([0.2, 0.2, math.nan, 0.2, 0.2, 0.2, 0.2]),
     'nominal command value 2 is nan'),
    ('inf command', 'u', np.array([0.2, 0.2, 0.2, math.inf, 0.2, 0.2, 0.2]),
     'nominal command value 3 is inf'),
    ('short command', 'u', np.full(3, 0.2), 'nominal command has 3 values, expected 7'),
    ('missing joint', 'q', (START[:6], JOINTS[:6]), "joint state is missing joint 'joint_7'"),
    ('nan position', 'q', (START[:4] + [math.nan] + START[5:], JOINTS),
     "position of 'joint_5' is nan"),
]


@pytest.mark.parametrize('label,which,value,warning', BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_refused_then_recovers(filt, label, which, value, warning):
    probe, p = filt
    good_u, good_q = np.full(7, 0.2), probe.joint_state(START)
    probe.u, probe.q = good_u, good_q
    assert probe.wait_cmd(lambda c: np.allclose(c, good_u), EVENTUALLY)
    if which == 'u':
        probe.u = value
    else:
        probe.q = probe.joint_state(*value)
    assert probe.wait_cmd(is_zero, EVENTUALLY), f'{label}: output not zero'
    probe.spin(0.2)
    assert all(is_zero(c) for _, c in probe.cmds[-10:])
    assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['invalid'], EVENTUALLY)
    assert _log_has(p, warning, 3.0, probe), f'no warning "{warning}"'
    probe.u, probe.q = good_u, good_q
    assert probe.wait_cmd(lambda c: np.allclose(c, good_u), EVENTUALLY), f'{label}: no recovery'
    assert all(np.all(np.isfinite(c)) for _, c in probe.cmds)


def test_runtime_parameters(filt):
    probe, p = filt
    probe.u, probe.q = np.full(7, 0.2), probe.joint_state(START)
    (r,) = probe.set_params(velocity_scale=0.1)
    assert r.successful, r.reason
    vmax = 0.1 * 1.2218  # joints 5-7 have the smallest limit
    assert probe.wait_cmd(lambda c: np.max(np.abs(c)) <= 0.1 * 1.3963 + 1e-9
                          and np.isclose(c[6], vmax), 2.0)
    (r,) = probe.set_params(method='passthrough')
    assert r.successful, r.reason
    assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['passthrough'], EVENTUALLY)
    refused = {'risk': 1.0, 'velocity_scale': 0.0, 'method': 'fastest', 'kappa': -1.0,
               'margin': 0.01, 'samples': -5, 'command_timeout': 0.0}
    for name, value in refused.items():
        (r,) = probe.set_params(**{name: value})
        assert not r.successful and r.reason, name
        assert name in r.reason or 'read-only' in r.reason, r.reason
    (r,) = probe.set_params(velocity_scale=1.0)
    assert r.successful
    results = probe.set_params(method='sampled_cbf', samples=100)
    assert all(r.successful for r in results), [r.reason for r in results]
    assert probe.wait(lambda: probe.status[-1][COL['state']] == STATE_CODES['fast'], EVENTUALLY)
    assert probe.wait_cmd(lambda c: np.allclose(c, 0.2), EVENTUALLY)


def test_obstacles_change_the_command(filt, near_ball):
    probe, p = filt
    q, u = near_ball
    probe.q, probe.u = probe.joint_state(q), u
    assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY), 'no obstacle: expected u_nom'
    probe.pub_obs.publish(marker(1))
    assert probe.wait_cmd(lambda c: np.linalg.norm(c - u) > 0.1, EVENTUALLY), \
        'the ball did not change the command'
    assert probe.wait(lambda: probe.status[-1][COL['h']] < 0.01, EVENTUALLY)  # the ball is nearest
    probe.pub_obs.publish(marker(1, action=Marker.DELETE))
    assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY)
    # bad size and foreign frame: refused, zero until corrected or deleted
    probe.pub_obs.publish(marker(2, scale=(-0.1, 0.1, 0.1), pos=(2.0, 2.0, 2.0)))
    assert probe.wait_cmd(is_zero, EVENTUALLY)
    assert _log_has(p, "marker 'test/2': scale.x must be positive", 3.0, probe)
    probe.pub_obs.publish(marker(2, pos=(2.0, 2.0, 2.0)))
    assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY)
    probe.pub_obs.publish(marker(3, frame='world', pos=(2.0, 2.0, 2.0)))
    assert probe.wait_cmd(is_zero, EVENTUALLY)
    assert _log_has(p, "frame 'world' is not the scene frame 'base_link'", 3.0, probe)
    probe.pub_obs.publish(marker(0, action=Marker.DELETEALL, ns=''))
    assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY)
    probe.pub_obs.publish(marker(4, mtype=Marker.CUBE, scale=(0.1, 0.1, 0.1)))
    assert probe.wait_cmd(lambda c: np.linalg.norm(c - u) > 0.1, EVENTUALLY)
    probe.pub_obs.publish(marker(0, action=Marker.DELETEALL, ns='test'))
    assert probe.wait_cmd(lambda c: np.allclose(c, u), EVENTUALLY)


@pytest.mark.parametrize('args,message', [
    (['-p', 'risk:=1.5'], "parameter 'risk' must be in (0, 1)"),
    (['-p', 'kappa:=5'], "parameter 'kappa' must be a double"),
    (['-p', 'method:=magic'], "parameter 'method' must be one of"),
    (['-p', 'urdf_path:=/nonexistent/arm.urdf'], 'URDF file not found'),
    (['-p', 'scene_file:=no_such_scene'], "parameter 'scene_file'"),
], ids=['range', 'type', 'choice', 'urdf', 'scene'])
def test_startup_validation(tmp_path, args, message):
    p = start_node(tmp_path, 'filter_node', '-r', '__ns:=/bad', *args)
    try:
        rc = p.wait(30)
    finally:
        stop_node(p)
    log = p.log.read_text()
    assert rc == 2, log
    errors = [ln for ln in log.splitlines() if 'error' in ln]
    assert len(errors) == 1 and message in errors[0], log
    assert 'Traceback' not in log


def test_follower_replans_when_the_arm_is_held(ros, tmp_path):
    """waypoint_follower with replan:=true (shelf_left): an arm that does not
    move although commanded is a deadlock; the node decides on a route (a
    shift, or keeping it) and logs it, and its commands stay inside
    velocity_scale x the limits. Without replan the same hold logs nothing,
    checked once that node has published twice the judging window's ticks: a
    replanning node decides at the first tick with a full window of history,
    and a timer never ticks faster than its rate, so this is at least two
    windows of the node's time. Ticks and the log line, not fixed waits, so
    that a loaded machine (fewer ticks a second, a route search of seconds)
    changes how long the test takes, not what it checks."""
    from cbf_filter.core.paths import default_urdf
    from cbf_filter.core.robot.model import Robot
    from cbf_filter.planner.replan import ReplanConfig
    vmax = 0.5 * Robot.from_file(default_urdf()).velocity
    window_ticks = int(ReplanConfig().window * 100)  # the follower's rate_hz default: 100
    for replan, ns in ((True, '/rp'), (False, '/norp')):
        probe = Probe(*ros, ns=ns)
        cmds = []
        probe.node.create_subscription(Float64MultiArray, f'{ns}/waypoint_follower/nominal_command',
                                       lambda m, cmds=cmds: cmds.append(np.array(m.data)), 50)
        p = start_node(tmp_path, 'waypoint_follower', '-r', f'__ns:={ns}', '-p',
                       'scene_file:=shelf_left', '-p', f'replan:={str(replan).lower()}',
                       tag=ns[1:])
        try:
            probe.q = probe.joint_state([-0.0089, -0.4383, 3.1522, -2.1559, 0.0153, 0.1476,
                                         1.5590])  # the scene's start, held there
            assert probe.wait(lambda: len(cmds) > 10, 60.0), 'no nominal command'  # noqa: B023 (waited on here)
            if replan:
                assert _log_has(p, 'stalled:', 60.0, probe), p.log.read_text()
            else:
                # (A tick's log line is written before its command is published.)
                assert probe.wait(lambda: len(cmds) >= 2 * window_ticks, 60.0), \
                    f'{len(cmds)} nominal commands'  # noqa: B023 (waited on here)
                assert 'stalled:' not in p.log.read_text(), p.log.read_text()
            assert all(np.all(np.abs(c) <= vmax + 1e-9) for c in cmds)
        finally:
            stop_node(p)


def test_closed_loop_reaches_goal_where_passthrough_collides(scene_file, tmp_path):
    """mock_arm -> filter_node -> waypoint_follower as processes (the demo
    runner), default parameters. Runs whatever the machine's load: the node
    predicts the state over the measurement's age and widens the horizon to
    its measured tick periods."""
    from cbf_filter.tools.demo import run, summary
    safe = run(str(scene_file), 'sampled_cbf', 25.0, tmp_path / 'cbf', progress=False)
    assert not safe.error, summary(safe)
    assert safe.goal_reached, summary(safe)
    assert safe.min_clearance_mm > 0.0, summary(safe)
    assert Path(safe.plot).is_file()
    raw = run(str(scene_file), 'passthrough', 25.0, tmp_path / 'raw', progress=False)
    assert not raw.error, summary(raw)
    assert raw.min_clearance_mm < 0.0, summary(raw)
