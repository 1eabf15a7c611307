"""One clock (issue 36), through a real filter_node: joint states stamped off
its clock by ±100 ms and ±0.5 s, nominal trajectories stamped ahead (waiting
for their stamp, or refused beyond ``nominal_max_lead``) and behind their
last point. Each one is refused as stale with its offset in the diagnostics
and the log, the output is zero while it lasts, and the first good message
ends it. ``accept_foreign_clock`` makes a constant delay invisible, as
docs/safety.md ("Clocks") says.

The driver, the fault window and the filter process are test_faults.py's
(a filter of this module's own, on the same far-ball scene).
"""
from __future__ import annotations

import re

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cbf_filter.nodes.command_msgs import command_expiry
from rosproc import EVENTUALLY, stop_node
from test_faults import (COL, JOINTS, NORMAL, STALE, U_OK, Driver, _start_filter,  # noqa: F401
                         driver_in, drv, fault, filter_proc, node_scene_file, robot)

U2 = np.array([0.0, 0.08, 0.0, 0.0, 0.0, 0.0, 0.0])  # the trajectories' velocity (not U_OK)


def _time(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _offset_stamp(d: Driver, offset: float):
    """Stamps ``offset`` s from the driver's clock (the filter's: one machine)."""
    return lambda: _time(d.node.get_clock().now().nanoseconds + int(offset * 1e9))


def _logged(d: Driver, text: str) -> bool:
    return text in d.proc.log.read_text()


@pytest.mark.parametrize('offset', [-0.1, 0.1, -0.5, 0.5])
def test_joint_states_off_this_clock_are_stale_with_their_offset(drv, offset):  # noqa: F811
    where = 'ahead of' if offset > 0 else 'behind'
    words = ('joint_states stamped', f's {where} this clock',
             'clock_tolerance' if offset > 0 else 'max_state_age', 'unsynchronised clocks')

    def inject(d):
        d.stamp_fn = _offset_stamp(d, offset)
    text = fault(drv, inject, *words, seen=STALE)  # zero while it lasts, then normal again
    # the offset as measured on arrival: the stamp's offset, less (ahead) or plus
    # (behind) the delivery time
    told = float(re.search(r'joint_states stamped (\d+\.\d+) s', text).group(1))
    assert abs(offset) - 0.05 < told < abs(offset) + 0.05, text
    assert re.search(rf'refused: joint_states stamped \d+\.\d+ s {where} this clock',
                     drv.proc.log.read_text()), drv.proc.log.read_text()[-2000:]


def _trajectory(stamp_ns: int, u=U2, duration: float = 1.0) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(JOINTS))
    msg.header.stamp = _time(stamp_ns)
    msg.points = [JointTrajectoryPoint(velocities=[float(v) for v in u],
                                       time_from_start=Duration(sec=int(t), nanosec=0))
                  for t in (0.0, duration)]
    return msg


@pytest.mark.parametrize('offset, words', [
    (-3600.0, ('s behind this clock, past its last point', 'clock_tolerance')),
    (3600.0, ('s ahead of this clock', 'nominal_max_lead')),
])
def test_a_nominal_trajectory_off_its_time_is_refused(drv, offset, words):  # noqa: F811
    """The same trajectory (one stamp, an hour off) sent at 100 Hz: stale
    with its offset for as long as it comes, zero, then normal again."""
    def inject(d):
        stamp = d.node.get_clock().now().nanoseconds + int(offset * 1e9)
        d.u, d.traj_fn = None, lambda: _trajectory(stamp)
    text = fault(drv, inject, 'nominal trajectory stamped', *words, seen=STALE)
    told = float(re.search(r'nominal trajectory stamped (\d+\.\d+) s', text).group(1))
    assert abs(offset) - 1.0 < told < abs(offset) + 10.0, text
    assert re.search(rf'refused: nominal trajectory stamped \d+\.\d+ {words[0]}',
                     drv.proc.log.read_text()), drv.proc.log.read_text()[-2000:]


def test_a_nominal_trajectory_stamped_ahead_waits_for_its_stamp(drv):  # noqa: F811
    """0.4 s ahead (within nominal_max_lead): the velocity nominal sent before
    it runs until its stamp, then the trajectory's velocity; no command with
    the trajectory's velocity starts before the stamp."""
    seen: list[Float64MultiArray] = []
    sub = drv.node.create_subscription(Float64MultiArray, 'filter_node/filtered_command',
                                       seen.append, 100)
    try:
        drv.normal()  # the velocity nominal U_OK, filtered unchanged
        start = drv.node.get_clock().now().nanoseconds + 400_000_000
        k = len(seen)
        drv.u, drv.traj_fn = None, lambda: _trajectory(start)
        assert drv.wait(lambda: any(np.allclose(m.data, U2, atol=1e-12) for m in seen[k:]),
                        EVENTUALLY), [list(m.data) for m in seen[-3:]]
        after = seen[k:]
        early = [m for m in after if command_expiry(m) < start]  # over before the stamp
        assert early and all(np.allclose(m.data, U_OK, atol=1e-12) for m in early), \
            [list(m.data) for m in early[:3]]
        moved = [m for m in after if np.allclose(m.data, U2, atol=1e-12)]
        assert all(command_expiry(m) > start for m in moved)
    finally:
        drv.node.destroy_subscription(sub)
        drv.normal()


def test_accept_foreign_clock_hides_a_constant_delay(drv, tmp_path, node_scene_file,  # noqa: F811
                                                    robot):  # noqa: F811
    """With accept_foreign_clock a stream 100 ms behind from its first message
    is filtered as fresh (the delay is invisible: docs/safety.md#clocks);
    without it (the tests above) the same stream is stale."""
    # its own namespace: this module's other filter_node runs beside it
    p = _start_filter(tmp_path, '-r', '__ns:=/foreign', '-p', f'scene_file:={node_scene_file}',
                      '-p', 'tick_budget:=0.0', '-p', 'accept_foreign_clock:=true',
                      tag='_foreign')
    try:
        with driver_in(drv.node.context, '/foreign', robot, p) as d:
            d.stamp_fn = _offset_stamp(d, -0.1)
            assert d.wait(lambda: len(d.status) > 50 and all(
                s[COL['state']] in NORMAL for _, s in d.status[-20:]), 60.0), \
                (d.status[-1:], p.log.read_text()[-2000:])
            assert np.allclose(d.cmds[-1][1], U_OK, atol=1e-12)
            assert all(s[COL['q_age']] < 0.05 for _, s in d.status[-20:])  # 100 ms not counted
            assert 'behind this clock' not in p.log.read_text()
    finally:
        stop_node(p)


def test_refusals_are_counted_per_kind_of_reason():
    """Two kinds of nominal refusal alternating: each log line's "[repeated N
    more times]" counts its own kind (it once counted every nominal refusal,
    and was attached to whichever message came next)."""
    from types import SimpleNamespace

    from cbf_filter.nodes.filter_node import FilterBase
    from cbf_filter.nodes.node_state import Inputs
    from cbf_filter.nodes.throttle import Throttle

    class Log:
        def __init__(self) -> None:
            self.lines: list[str] = []

        def warning(self, text: str) -> None:
            self.lines.append(text)

    log = Log()
    me = SimpleNamespace(inputs=Inputs(), warn=Throttle(log, period=3600.0))
    for k in range(5):
        FilterBase._refuse(me, 'command', ValueError(f'nominal command value {k} is nan'))
        FilterBase._refuse(me, 'command', ValueError('nominal command has 6 values'))
    assert len(log.lines) == 2, log.lines  # one per kind, the rest left out
    me.warn.period = 0.0
    FilterBase._refuse(me, 'command', ValueError('nominal command has 6 values'))
    FilterBase._refuse(me, 'command', ValueError('nominal command value 9 is nan'))
    assert log.lines[2].startswith('refused: nominal command has 6 values'), log.lines
    assert '[repeated 4 more times' in log.lines[2], log.lines
    assert '[repeated 4 more times' in log.lines[3] and 'value 9 is nan' in log.lines[3]


def test_joint_states_behind_from_the_first_message_are_stale_not_waiting(
        drv, tmp_path, node_scene_file, robot):  # noqa: F811
    """The issue's case: a stream 100 ms behind this clock from its very
    first message. Stale with the offset (not 'waiting', not fresh), zero,
    and normal on the first state stamped on this clock."""
    p = _start_filter(tmp_path, '-r', '__ns:=/late', '-p', f'scene_file:={node_scene_file}',
                      '-p', 'tick_budget:=0.0', tag='_late')
    try:
        with driver_in(drv.node.context, '/late', robot, p) as d:
            d.stamp_fn = _offset_stamp(d, -0.1)
            assert d.wait(lambda: len(d.status) > 30, 60.0), p.log.read_text()[-2000:]
            assert all(s[COL['state']] in STALE for _, s in d.status), \
                [s[COL['state']] for _, s in d.status]
            assert all(np.all(u == 0.0) for _, u in d.cmds)
            d.diag_names((0, 0, 0), 'joint_states stamped', 's behind this clock',
                         'max_state_age')
            d.stamp_fn = None  # on this clock from now on
            assert d.wait(lambda: d.status[-1][1][COL['state']] in NORMAL, EVENTUALLY), \
                d.diag[-1:]
    finally:
        stop_node(p)
