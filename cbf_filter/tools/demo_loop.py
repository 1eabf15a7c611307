"""The demo's live side: the monitor node, the run-time parameter changes
and the loop that spins until the goal or the time limit
(:func:`cbf_filter.tools.demo.run` drives them)."""
from __future__ import annotations

import math
import sys
import time

def _outcome(future) -> tuple[bool, str]:
    """(successful, reasons) of a SetParameters call."""
    if not future.done() or future.result() is None:
        return False, 'no answer'
    rs = future.result().results
    return all(r.successful for r in rs), '; '.join(r.reason for r in rs if r.reason)


class Monitor:
    """The demo's own node: the true clearance from joint_states, the
    filter's status rows, the follower's arrival, the diagnostics."""

    def __init__(self, domain: int, robot, dist) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64MultiArray
        self.robot, self.dist = robot, dist
        self.states: list = []
        self.status: list = []
        self.diag: list = []
        self.arrived = False
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        node = self.node = rclpy.create_node('demo_monitor', context=self.ctx)
        node.create_subscription(JointState, '/joint_states', self.on_state, 50)
        node.create_subscription(Float64MultiArray, '/filter_node/status',
                                 lambda m: self.status.append(list(m.data)), 50)
        node.create_subscription(Bool, '/waypoint_follower/arrived', self.on_arrived, 10)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(node)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)

    def on_state(self, msg) -> None:
        from cbf_filter.nodes.inputs import joint_positions
        try:
            q = joint_positions(msg, self.robot.joint_names)
        except ValueError:
            return
        self.states.append((time.monotonic(), self.dist.h(q)))

    def on_arrived(self, msg) -> None:
        self.arrived = self.arrived or msg.data

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _progress(now: float, t0: float, duration: float, status: list, states: list,
              next_print: float) -> float:
    """The progress line (one line every 2 s to a log, a live line on a
    terminal); the time of the next one."""
    from cbf_filter.core.filter.states import STATE_CODES
    from cbf_filter.nodes.status import STATUS_FIELDS
    col = {f: i for i, f in enumerate(STATUS_FIELDS)}
    names = {v: k for k, v in STATE_CODES.items()}
    s = status[-1]
    if not sys.stdout.isatty():  # a log, not a terminal: one line every 2 s
        sys.stdout.write(f' t {now - t0:5.1f}/{duration:g} s | '
                         f'{names.get(int(s[0]), "?")} | h {s[col["h"]] * 1e3:.1f} mm | '
                         f'fallbacks {int(s[col["fallbacks"]])}\n')
        return now + 2.0
    h = min((h for _, h in states), default=math.nan)
    sys.stdout.write(
        f'\r t {now - t0:5.1f}/{duration:g} s | {names.get(int(s[0]), "?"):11s}'
        f' | h {s[col["h"]] * 1e3:7.1f} mm (min {h * 1e3:6.1f}) | tick '
        f'{s[col["tick_ms"]]:5.2f} ms | fallbacks {int(s[col["fallbacks"]])}   ')
    sys.stdout.flush()
    return now + 0.2


class ParamChanges:
    """The run-time parameter changes, sent at their times through
    filter_node's set_parameters service."""

    def __init__(self, node, changes: list | None) -> None:
        self.changes = sorted(changes or [], key=lambda c: c[0])
        self.pending: list = []
        if self.changes:
            from rcl_interfaces.srv import SetParameters
            self.client = node.create_client(SetParameters, '/filter_node/set_parameters')

    def send_due(self, elapsed: float) -> None:
        if self.changes and elapsed >= self.changes[0][0]:
            from rcl_interfaces.srv import SetParameters
            from rclpy.parameter import Parameter
            values = self.changes.pop(0)[1]
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            self.pending.append((sorted(values), self.client.call_async(req)))

    def results(self, executor) -> list:
        """Each change's (names, successful, reason), waiting up to 5 s."""
        deadline = time.monotonic() + 5.0
        while any(not f.done() for _, f in self.pending) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        return [(k, *_outcome(f)) for k, f in self.pending]


def spin_loop(mon: Monitor, procs, params: ParamChanges, camera: bool,
              duration: float, progress: bool) -> tuple[float | None, float, str]:
    """Spin until the goal is reached (+ 0.5 s), ``duration`` passes or a node
    exits: (the time the loop started or None, the time waited from, error).
    The follower starts once the monitor hears the arm and the filter, so
    that the whole motion is on record."""
    from cbf_filter.core.filter.states import STATE_CODES
    t_start = time.monotonic()
    t_ref: float | None = None
    next_print, t_arrived = 0.0, None
    while True:
        mon.executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        dead = [n for n, p in procs.procs.items() if p.poll() is not None]
        if dead:
            return t_ref, t_start, f'{dead[0]} exited with code {procs.procs[dead[0]].returncode}'
        if t_ref is None:
            if 'waypoint_follower' not in procs.procs and mon.states and mon.diag:
                procs.start('waypoint_follower')
            # With a camera, the run's time starts once the filter has its first
            # cloud (until then it holds the arm: state waiting).
            if mon.status and (not camera or mon.status[-1][0] != STATE_CODES['waiting']):
                t_ref = now
            elif now - t_start > 60.0:
                return t_ref, t_start, 'the loop did not start within 60 s'
            continue
        params.send_due(now - t_ref)
        if mon.arrived and t_arrived is None:
            t_arrived = now
        if (t_arrived is not None and now - t_arrived > 0.5) or now - t_ref > duration:
            return t_ref, t_start, ''
        if progress and now >= next_print and mon.status:
            next_print = _progress(now, t_ref, duration, mon.status, mon.states, next_print)
