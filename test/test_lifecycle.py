"""filter_lifecycle_node through the lifecycle_msgs services, as a real process.

The test process plays supervisor, planner and arm: it calls
``/<name>/change_state`` and ``get_state`` (each test its own node name), publishes
``joint_states`` and ``~/nominal_command`` and reads ``~/filtered_command``
and ``~/filtered_trajectory``.
"""
import time

import numpy as np
import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from rosproc import probe_node, query_service, start_node, stop_node

NODE = '/filter_lifecycle_node'
JOINTS = [f'joint_{i}' for i in range(1, 8)]
Q = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
U = [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
T = Transition
#: s: a publisher made or destroyed in the node's process reaches this
#: process's graph by discovery, later on a loaded machine; waited for, not assumed.
GRAPH = 10.0
#: s a service call waits for its answer before it is settled or asked again, and how often.
ANSWER, ATTEMPTS = 7.0, 3
#: the primary state each transition ends in when taken
GOAL = {T.TRANSITION_CONFIGURE: State.PRIMARY_STATE_INACTIVE,
        T.TRANSITION_ACTIVATE: State.PRIMARY_STATE_ACTIVE,
        T.TRANSITION_DEACTIVATE: State.PRIMARY_STATE_INACTIVE,
        T.TRANSITION_CLEANUP: State.PRIMARY_STATE_UNCONFIGURED,
        T.TRANSITION_UNCONFIGURED_SHUTDOWN: State.PRIMARY_STATE_FINALIZED,
        T.TRANSITION_INACTIVE_SHUTDOWN: State.PRIMARY_STATE_FINALIZED,
        T.TRANSITION_ACTIVE_SHUTDOWN: State.PRIMARY_STATE_FINALIZED}


class Supervisor:
    """Calls the managed node ``name``'s services, publishes its inputs and
    collects its outputs."""

    def __init__(self, node, ex, name: str = NODE) -> None:
        self.node, self.ex, self.name = node, ex, name
        self.change = node.create_client(ChangeState, f'{name}/change_state')
        self.get = node.create_client(GetState, f'{name}/get_state')
        self.params = node.create_client(SetParameters, f'{name}/set_parameters')
        self.pub_q = node.create_publisher(JointState, '/joint_states', 10)
        self.pub_u = node.create_publisher(Float64MultiArray, f'{name}/nominal_command', 10)
        self.cmds, self.trajs = [], []
        node.create_subscription(Float64MultiArray, f'{name}/filtered_command',
                                 lambda m: self.cmds.append(np.array(m.data)), 50)
        node.create_subscription(JointTrajectory, f'{name}/filtered_trajectory',
                                 lambda m: self.trajs.append(m), 50)
        self.q = None  # joint state published with the nominal; None: neither

    def spin(self, wall: float, pred=lambda: False) -> bool:
        end, nxt = time.monotonic() + wall, 0.0
        while time.monotonic() < end:
            if self.q is not None and time.monotonic() >= nxt:
                nxt = time.monotonic() + 0.01
                self.pub_q.publish(JointState(name=JOINTS, position=self.q))
                self.pub_u.publish(Float64MultiArray(data=U))
            self.ex.spin_once(timeout_sec=0.005)
            if pred():
                return True
        return False

    def ask(self, client, request):
        """One call: the response, or None when none came within ANSWER s."""
        assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        future = client.call_async(request)
        return future.result() if self.spin(ANSWER, future.done) else None

    def query(self, client, request):
        """The response to a call that changes nothing (asked again if lost)."""
        assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        return query_service(client, request, lambda pred, wall: self.spin(wall, pred),
                             ANSWER, ATTEMPTS)

    def state(self) -> int:
        return self.query(self.get, GetState.Request()).current_state.id

    def transition(self, tid: int) -> bool:
        """``change_state``'s success. A request or its response can be lost
        while the two processes still discover each other (a clean clone's
        run once had no answer in 20 s, with a fresh node name), so a call
        without an answer is settled by the state: at the transition's goal it
        was taken, else it is asked again (a refused transition leaves the
        state as it was, so asking again gives the same refusal)."""
        for _ in range(ATTEMPTS):
            if (res := self.ask(self.change, ChangeState.Request(transition=T(id=tid)))) is not None:
                return res.success
            if self.state() == GOAL[tid]:
                return True
        raise AssertionError(f'{self.change.srv_name}: no answer in {ATTEMPTS} attempts')

    def zero_last(self) -> bool:
        """Whether the newest command received is zero. Waited for, not
        read after a fixed time: a loaded test process can still be working
        through the commands published before the transition (in order, so
        once the zero is the newest, every earlier one has arrived)."""
        return bool(self.cmds) and _is_zero(self.cmds[-1])

    def publishers(self) -> int:
        """Publishers of ``~/filtered_command`` in this process's graph cache."""
        return self.node.count_publishers(f'{self.name}/filtered_command')


def start_managed(ros, tmp_path, *args: str, gen3: bool = True):
    """filter_lifecycle_node under a name of its own (the test's directory
    name) and its Supervisor. Why not the default name: the node a previous
    test stopped can linger in this process's graph cache, so
    ``wait_for_service`` would pass on it and the request go to a process
    that is gone."""
    name = 'lc_' + ''.join(c if c.isalnum() else '_' for c in tmp_path.name)
    p = start_node(tmp_path, 'filter_lifecycle_node', '-r', f'__node:={name}', *args, gen3=gen3)
    return p, Supervisor(*ros, name=f'/{name}')


@pytest.fixture(scope='module')
def ros():
    with probe_node('test_lifecycle_probe') as probe:
        yield probe


def _log(p) -> str:
    return p.log.read_text()


def _is_zero(c) -> bool:
    return c is not None and np.allclose(c, 0.0)


def test_configure_activate_deactivate_cleanup_shutdown(ros, tmp_path):
    p, s = start_managed(ros, tmp_path)
    try:
        assert s.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert s.transition(T.TRANSITION_CONFIGURE), _log(p)
        assert s.state() == State.PRIMARY_STATE_INACTIVE
        # Configured, inactive: inputs are taken, nothing is commanded.
        s.spin(0.5)
        assert not s.cmds, 'commanded while inactive'
        # Activate before any joint state (a manager brings the stack up in order): it
        # succeeds, and the node commands zero until its inputs are valid.
        assert s.transition(T.TRANSITION_ACTIVATE), _log(p)
        assert s.state() == State.PRIMARY_STATE_ACTIVE
        assert s.spin(GRAPH, lambda: len(s.cmds) > 5), 'no zero while waiting for inputs'
        assert all(_is_zero(c) for c in s.cmds), s.cmds[-3:]
        s.q = [float('nan')] * 7  # refused: still zero
        s.spin(1.0)
        assert all(_is_zero(c) for c in s.cmds), s.cmds[-3:]
        log = _log(p)
        assert 'activated without valid inputs: no joint state accepted yet' in log, log
        # Valid inputs: commands flow.
        s.q = Q
        assert s.spin(20.0, lambda: len(s.cmds) > 20 and np.allclose(s.cmds[-1], U)), s.cmds[-3:]
        # Deactivate: zero (array, and a trajectory at rest at the last state), then silence.
        assert s.transition(T.TRANSITION_DEACTIVATE)
        assert s.spin(GRAPH, lambda: s.zero_last() and bool(s.trajs) and np.allclose(
            [v for pt in s.trajs[-1].points for v in pt.velocities], 0.0)), s.cmds[-3:]
        last = s.trajs[-1]
        assert np.allclose(last.points[0].positions, Q) and np.allclose(
            [v for pt in last.points for v in pt.velocities], 0.0)
        n = len(s.cmds)
        s.spin(1.0)
        assert len(s.cmds) == n, 'commands after deactivate'
        # Cleanup: zero, unconfigured, its topics gone; configure works again.
        assert s.transition(T.TRANSITION_CLEANUP)
        assert s.spin(GRAPH, s.zero_last), s.cmds[-3:]
        assert s.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert s.spin(GRAPH, lambda: s.publishers() == 0), s.publishers()
        assert s.spin(GRAPH, lambda: s.node.count_subscribers('/joint_states') == 0)
        res = s.query(s.params, SetParameters.Request(parameters=[  # refused: changes nothing
            Parameter('kappa', value=5.0).to_parameter_msg()]))
        assert not res.results[0].successful and 'not configured' in res.results[0].reason
        assert s.transition(T.TRANSITION_CONFIGURE), _log(p)
        assert s.spin(GRAPH, lambda: s.publishers() == 1), s.publishers()
        s.spin(0.5)
        assert s.transition(T.TRANSITION_ACTIVATE), _log(p)
        n = len(s.cmds)
        assert s.spin(20.0, lambda: len(s.cmds) > n + 10 and np.allclose(s.cmds[-1], U))
        # Shutdown from active: zero, finalized.
        assert s.transition(T.TRANSITION_ACTIVE_SHUTDOWN)
        assert s.spin(GRAPH, s.zero_last), s.cmds[-3:]
        assert s.state() == State.PRIMARY_STATE_FINALIZED
        n = len(s.cmds)
        s.spin(0.5)
        assert len(s.cmds) == n
    finally:
        rc = stop_node(p)
    assert rc == 0, _log(p)


@pytest.mark.parametrize('args, gen3, reason', [
    (('-p', 'scene_file:=no_such_scene'), True, "parameter 'scene_file'"),
    ((), False, 'the robot_description topic route is not supported here'),
    (('-p', 'urdf_path:=/nonexistent/arm.urdf'), False, 'arm.urdf'),
])
def test_configure_failure_stays_unconfigured(ros, tmp_path, args, gen3, reason):
    p, s = start_managed(ros, tmp_path, *args, gen3=gen3)
    try:
        assert not s.transition(T.TRANSITION_CONFIGURE)
        assert s.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert s.publishers() == 0
    finally:
        stop_node(p)
    log = _log(p)
    assert 'configure failed, staying unconfigured: ' in log and reason in log, log
