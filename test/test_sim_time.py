"""``use_sim_time: true`` at start-up, through a real filter_node.

The test process is the simulator: it publishes ``/clock``
(rosgraph_msgs/Clock) from 1000 s on, joint states stamped on that clock and
a nominal, and reads ``~/filtered_command`` and ``~/status``. One clock in the
node: the tick timer, the inputs' ages (``command_timeout``), the status
time, the command's expiry and the stamp lag all follow ``/clock``; when it
stops, the timer stops and nothing is commanded.
"""
import re
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cbf_filter.nodes.cloud_msg import cloud_message
from cbf_filter.nodes.command_msgs import command_expiry
from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.status import STATUS_FIELDS
from rosproc import probe_node, start_node, stop_node

JOINTS = [f'joint_{i}' for i in range(1, 8)]
Q = [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
U = [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
SIM_START = 1000.0  # s: far from the wall clock (~1.8e9 s), so the two cannot be confused


class Sim:
    """A simulated clock advancing ``rate`` x real time, with the inputs."""

    def __init__(self, node, ex) -> None:
        self.node, self.ex = node, ex
        self.pub_clock = node.create_publisher(Clock, '/clock', 10)
        self.pub_q = node.create_publisher(JointState, '/joint_states', 10)
        self.pub_u = node.create_publisher(Float64MultiArray, '/filter_node/nominal_command', 10)
        self.cmds, self.status = [], []  # (sim time at arrival, message / array)
        node.create_subscription(Float64MultiArray, '/filter_node/filtered_command',
                                 lambda m: self.cmds.append((self.t, m)), 50)
        node.create_subscription(Float64MultiArray, '/filter_node/status',
                                 lambda m: self.status.append((self.t, np.array(m.data))), 50)
        self.t = SIM_START
        self.rate, self.inputs, self.lag = 1.0, True, 0.02
        self.cloud, self.pub_cloud, self._k = None, None, 0  # (N, 3) points sent at 10 Hz

    def run(self, wall: float, pred=lambda: False) -> bool:
        """Publish for ``wall`` s (real time): clock every 10 ms, inputs with it."""
        end, last = time.monotonic() + wall, time.monotonic()
        nxt = last
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= nxt:
                nxt = now + 0.01
                self.t += self.rate * (now - last)
                last = now
                if self.rate > 0:
                    sec, nsec = divmod(int(round(self.t * 1e9)), 10**9)
                    self.pub_clock.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
                if self.inputs:
                    js = JointState(name=JOINTS, position=Q)
                    stamp = int(round((self.t - self.lag) * 1e9))
                    js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 10**9)
                    self.pub_q.publish(js)
                    self.pub_u.publish(Float64MultiArray(data=U))
                    self._k += 1
                    if self.cloud is not None and self._k % 10 == 0:
                        self.pub_cloud.publish(cloud_message(self.cloud, 'cam', js.header.stamp))
            self.ex.spin_once(timeout_sec=0.002)
            if pred():
                return True
        return False


@pytest.fixture
def sim(tmp_path):
    p = start_node(tmp_path, 'filter_node', '-p', 'use_sim_time:=true', '-p',
                   'command_out_type:=velocity')
    try:
        with probe_node('test_sim_time_probe') as (node, ex):
            s = Sim(node, ex)
            s.proc = p
            yield s
    finally:
        stop_node(p)


def _log(sim) -> str:
    return sim.proc.log.read_text()


def _moving(sim) -> list:
    return [(t, m) for t, m in sim.cmds if np.any(np.array(m.data) != 0.0)]


def test_filters_on_the_sim_clock(sim):
    assert sim.run(40.0, lambda: len(_moving(sim)) >= 20), _log(sim)
    t, msg = _moving(sim)[-1]
    assert np.allclose(msg.data, U, atol=1e-9)  # far from anything: unchanged
    # The expiry is stamp + command_validity (0.03 s) on the sim clock, not the wall clock.
    expiry = command_expiry(msg) * 1e-9
    assert t - 0.5 < expiry < t + 0.5, (expiry, t)
    rows = [r for _, r in sim.status if r[COL['state']] == STATE_CODES['fast']]
    assert rows, [r[COL['state']] for _, r in sim.status]
    # Status time counts sim seconds from the first tick; far below SIM_START.
    assert 0.0 <= rows[-1][COL['time']] < 60.0, rows[-1][COL['time']]
    # The joint states are stamped 20 ms behind the sim clock: the node sees that lag
    # (against the wall clock it would be implausible and taken as 0).
    assert all(r[COL['q_age']] >= 0.015 for r in rows[-10:]), [r[COL['q_age']] for r in rows]


def test_clock_stopped_timer_stops(sim):
    assert sim.run(40.0, lambda: len(_moving(sim)) >= 20), _log(sim)
    sim.rate = 0.0  # /clock no longer published; inputs go on
    sim.run(0.3)
    n = len(sim.cmds)
    sim.run(1.5)
    assert len(sim.cmds) == n, f'{len(sim.cmds) - n} commands while /clock stood still'
    sim.rate = 1.0
    assert sim.run(10.0, lambda: len(sim.cmds) > n + 10), 'no commands once /clock resumed'
    assert np.allclose(sim.cmds[-1][1].data, U, atol=1e-9)


def test_staleness_on_the_sim_clock(sim):
    """At a tenth of real time, inputs stopped for 0.2 s of wall time are
    20 ms old on the sim clock: still fresh (max_state_age 50 ms,
    command_timeout 100 ms); after 2 s more (220 ms sim) they are stale, and
    the ages in the reasons are sim milliseconds (wall ones would be 10x)."""
    assert sim.run(40.0, lambda: len(_moving(sim)) >= 20), _log(sim)
    sim.rate, sim.inputs = 0.1, False
    sim.run(0.2)
    states = [r[COL['state']] for _, r in sim.status[-3:]]
    assert STATE_CODES['stale'] not in states, states
    assert sim.run(4.0, lambda: sim.status[-1][1][COL['state']] == STATE_CODES['stale'])
    assert np.allclose(sim.cmds[-1][1].data, 0.0)
    assert 'joint state is' in _log(sim) or 'nominal command is' in _log(sim)
    ages = [float(w) for w in re.findall(r'is (\d+) ms old', _log(sim))]
    # Sim ms, not wall ms (those would be 10x); past max_state_age (50 ms), printed in
    # whole ms, so an age of 50.4 ms reads 50.
    assert ages and all(50 <= a < 450 for a in ages), ages


def test_a_cloud_on_the_sim_clock_is_taken(tmp_path):
    """With a cloud preprocessed in its own process (the default), the
    child judges the cloud stamps on the filter's clock, /clock here: clouds
    stamped on the sim clock are accepted and the filter filters (on the
    wall clock they would be 1.8e9 s behind, refused as stale)."""
    from sensor_msgs.msg import PointCloud2
    p = start_node(tmp_path, 'filter_node', '-p', 'use_sim_time:=true', '-p',
                   'command_out_type:=velocity', '-p', 'cloud_topic:=/sim/points', '-p',
                   'cloud_frame:=cam', '-p', 'camera_position:=[0.0, 0.0, 1.5]')
    try:
        with probe_node('test_sim_cloud_probe') as (node, ex):
            sim = Sim(node, ex)
            sim.pub_cloud = node.create_publisher(PointCloud2, '/sim/points', 5)
            g = np.arange(-0.05, 0.0501, 0.01)
            x, y = np.meshgrid(g, g)  # a small patch far from the arm (scene [1, 1, 1])
            sim.cloud = np.stack([x.ravel() + 1.0, y.ravel() + 1.0, np.full(x.size, -0.5)],
                                 axis=1).astype(np.float32)
            sim.proc = p
            assert sim.run(60.0, lambda: len(_moving(sim)) >= 20), _log(sim)[-3000:]
            assert np.allclose(_moving(sim)[-1][1].data, U, atol=1e-9)
            assert 'ahead of this clock' not in _log(sim) and 'behind this clock' not in _log(sim)
    finally:
        stop_node(p)
