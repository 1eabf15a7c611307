"""command_watchdog: the arm brings to rest when a command runs out.

Forwards ``filter_node/filtered_command`` to
``forward_velocity_controller/commands`` (Float64MultiArray, one velocity per
joint, the expiry it carries kept in the layout: ``command_msgs``) as it
arrives, and stops the arm when the command runs out:

* at the command's own expiry (``valid_until`` in its layout, on this node's
  ROS clock; ``expiry_lead`` s earlier if set), when it carries one, or
  ``timeout`` s after it arrived, whichever comes first; a command that
  arrives already expired is not forwarded;
* with acceleration limits (``joint_limits_file`` / ``acceleration_limits``,
  the filter's): a synchronised stop from the last forwarded command at the
  limits, one step per ``1/rate_hz`` (``AccelerationLimits.brake_step``: each
  joint's velocity falls by at most ``a_j/rate_hz`` per step, on the
  command's line in joint space), then zero; without limits: zero at once;
* then zero at ``rate_hz`` until a new valid command arrives.

The zero is not polled for: one timer is reset to the deadline on every
command (``timer_period_ns`` + ``reset``), and how late the zero came
(publish time − deadline) is kept in the diagnostics and the exit log.
ros2_control's forward command controllers hold the last command they got,
so a filter that was killed, crashed or lost its network would otherwise
leave the arm running. A command with a wrong length or a NaN/Inf is
replaced by zero at once. ``/diagnostics``: '<node>: command watchdog', OK
while forwarding, WARN while zeroing (and why), ERROR after a refused input.
Run it next to the driver (the same host, supervised): it protects against
the filter going away, not against itself going away.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from cbf_filter.nodes.command_msgs import command_expiry, velocity_command
from cbf_filter.nodes.diagnostics import diagnostics
from cbf_filter.nodes.inputs import InputError, command_vector
from cbf_filter.nodes.status import float_array
from cbf_filter.nodes.params import Param, StartupError, declare
from cbf_filter.nodes.process import ZeroOnExit, run
from cbf_filter.nodes.robot_config import limit_params, load_limits
from cbf_filter.nodes.throttle import Throttle

NS = 1_000_000_000
PARAMS = (
    Param('timeout', 0.1, 'Publish zero velocity when the newest valid command is older '
          'than this (a command carrying an expiry: at the earlier of the two)', 's', 0.0,
          10.0, open_lo=True),
    Param('expiry_lead', 0.0, 'Publish the zero this long before a command\'s expiry (its '
          'wake-up and the transport to the controller; see docs/safety.md)', 's', 0.0, 1.0),
    Param('rate_hz', 100.0, 'Rate of the braking and zero commands while no valid command is '
          'in force', 'Hz', 1.0, 1000.0),
    Param('joint_count', 0, 'Values per command; 0 = the number of joints, else the length '
          'of the first command (no zeros before it)', '', 0, 1000),
    Param('joints', [], 'Joint names of the command, in order (their number is checked '
          'against joint_count when both are given)', array=str),
    Param('diagnostics_rate_hz', 1.0, 'Rate of /diagnostics (also sent on every state change)',
          'Hz', 0.1, 100.0),
    *limit_params()[:2],  # joint_limits_file, acceleration_limits: the braking
)
#: diagnostic_msgs/DiagnosticStatus levels: OK 0, WARN 1, ERROR 2.
LEVELS = {'forwarding': 0, 'waiting': 1, 'zeroing': 1, 'refused': 2}


def joint_count(p: dict) -> int | None:
    """The command length from ``joint_count`` and ``joints`` (None: the first
    command's). Raises StartupError when they disagree."""
    n, names = p['joint_count'], p['joints']
    if n and names and n != len(names):
        raise StartupError(f"parameter 'joint_count' is {n} but 'joints' names {len(names)} "
                           f"joints ({', '.join(names)})")
    return n or len(names) or None


def braking_limits(p: dict, n: int | None):
    """The limits the braking keeps (None: no limits, zero at once). The file
    is read for the ``joints``; values need the command length. Raises
    StartupError when the limits are asked for without them."""
    if not p['joint_limits_file'].strip() and not p['acceleration_limits']:
        return None
    names = list(p['joints'])
    if not names and p['joint_limits_file'].strip():
        raise StartupError("parameter 'joint_limits_file' needs 'joints' (the command's joint "
                           'names, in order) to read the file')
    if not names and not n:
        raise StartupError("parameter 'acceleration_limits' needs 'joints' or 'joint_count' "
                           '(the command length)')
    limits = load_limits(p, names or [f'joint {i + 1}' for i in range(n or 0)])
    return limits if limits.limited else None


class CommandWatchdog(Node):
    def __init__(self) -> None:
        super().__init__('command_watchdog')
        p = declare(self, PARAMS)
        self.timeout_ns, self.rate = int(round(p['timeout'] * NS)), p['rate_hz']
        self.lead_ns = int(round(p['expiry_lead'] * NS))
        self.out = ZeroOnExit(self, 'forward_velocity_controller/commands', joint_count(p))
        self.limits = braking_limits(p, self.out.n)
        self.state, self.reason = 'waiting', 'no command yet'
        self.deadline: tuple[int, str] | None = None  # (ns, 'expiry' | 'timeout') of the stop
        self.last_u: np.ndarray | None = None  # the last forwarded command
        self.brake: np.ndarray | None = None  # the last braking velocity sent, while braking
        self.stats = dict(forwarded=0, zeroed_at_expiry=0, zeroed_at_timeout=0,
                          expired_on_arrival=0, refused=0)
        self.late_ms: list[float] = []  # publish time - deadline of every deadline zero
        self.warn = Throttle(self.get_logger())
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.diag_name = f'{self.get_fully_qualified_name()}: command watchdog'
        self.create_subscription(Float64MultiArray, 'filter_node/filtered_command',
                                 self.on_command, 10)
        self.quiet_ns = int(round(NS / self.rate))
        self.timer = self.create_timer(1.0 / self.rate, self.on_timer)
        self.create_timer(1.0 / p['diagnostics_rate_hz'], self.publish_diagnostics)
        sub = self.resolve_topic_name('filter_node/filtered_command')
        stop = ('zero velocity' if self.limits is None else
                f'braking at the acceleration limits ({self.limits.source}) to zero velocity')
        self.get_logger().info(
            f'forwarding {sub} to {self.out.pub.topic_name}; {stop} at a command\'s '
            f'expiry, or {p["timeout"]:g} s after it arrived'
            + (f' ({self.out.n} joints)' if self.out.n else ''))

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _start_braking(self) -> None:
        """Brake from the last forwarded command (kept when already braking;
        nothing to brake without limits or motion)."""
        if self.brake is None and self.limits is not None and self.last_u is not None \
                and np.any(self.last_u):
            self.brake = self.last_u
        self.last_u = None

    def _zero(self) -> None:
        """No valid command in force: the next step of the stop (one timer
        period of a synchronised stop at the limits), zero once at rest."""
        if not self.out.n:
            return
        v = np.zeros(self.out.n)
        if self.brake is not None:
            v = self.brake = self.limits.brake_step(self.brake, 1.0 / self.rate)
            if not np.any(v):
                self.brake = None
        self.out.publish(float_array(v.tolist()))

    def _arm(self, period_ns: int) -> None:
        """The next timer call ``period_ns`` from now (then every ``period_ns``)."""
        self.timer.timer_period_ns = max(int(period_ns), 1)
        self.timer.reset()

    def _set(self, state: str, reason: str) -> None:
        changed = (state, reason) != (self.state, self.reason)
        self.state, self.reason = state, reason
        if changed:
            self.publish_diagnostics()

    def close(self) -> None:
        """On the way out (see process.run): zero velocity, the last command."""
        self.out.stop()
        self.get_logger().info(f'command_watchdog: exiting: {self._summary()}')

    # ------------------------------------------------------------ input
    def on_command(self, msg: Float64MultiArray) -> None:
        now = self._now()
        try:
            u = command_vector(msg, self.out.n or len(msg.data) or 1, 'filtered command')
        except InputError as exc:
            return self._refuse(str(exc))
        if self.out.n is None:
            self.out.n = u.size
        expiry = command_expiry(msg)
        deadline, kind = now + self.timeout_ns, 'timeout'
        if expiry is not None and expiry - self.lead_ns <= deadline:
            deadline, kind = expiry - self.lead_ns, 'expiry'
        if deadline <= now:
            self.stats['expired_on_arrival'] += 1
            self.deadline = None
            self._start_braking()
            self._zero()
            self._arm(self.quiet_ns)
            self.warn.warn('expired', f'a command arrived {(now - expiry) / 1e6:.1f} ms after '
                                      'its expiry (less expiry_lead): not forwarded, '
                                      + ('zero velocity' if self.brake is None else
                                         'braking at the acceleration limits') + ' instead')
            return self._set('zeroing', 'the last command arrived after its expiry')
        if self.state != 'forwarding':
            self.warn.warn('forwarding', 'command arrived: forwarding')
        self.stats['forwarded'] += 1
        self.out.publish(velocity_command(u, expiry))
        self.last_u, self.brake = u, None
        self.deadline = (deadline, kind)
        self._arm(deadline - now)
        self._set('forwarding', 'valid commands arrive')

    def _refuse(self, why: str) -> None:
        self.stats['refused'] += 1
        self.deadline = None
        self.warn.warn('input', f'refused: {why}; ' + (
            'publishing zero velocity' if self.limits is None else
            'braking to zero velocity at the acceleration limits'))
        self._start_braking()
        self._zero()
        self._arm(self.quiet_ns)
        self._set('refused', f'refused: {why}')

    # ------------------------------------------------------------ the zero
    def on_timer(self) -> None:
        now = self._now()
        if self.deadline is not None:
            deadline, kind = self.deadline
            if now < deadline:  # woken early (a clock adjustment): wait for the rest
                return self._arm(deadline - now)
            self._start_braking()
            tau = self._tau()
            self._zero()
            late = (now - deadline) / 1e6
            self.late_ms.append(late)
            self.stats[f'zeroed_at_{kind}'] += 1
            self.deadline = None
            self._arm(self.quiet_ns)
            why = ('the command expired' if kind == 'expiry' else
                   f'no valid command for {self.timeout_ns / 1e6:g} ms (timeout)')
            what = 'publishing zero velocity' if not tau else \
                f'braking to zero velocity at the acceleration limits in {tau:.3f} s'
            self.warn.warn(f'zero {kind}', f'{why}: {what} ({late:.2f} ms after the deadline), '
                                            f'then at {self.rate:g} Hz')
            return self._set('zeroing', why)
        self._zero()

    def _tau(self) -> float:
        """How long the braking under way takes (s; 0 when none)."""
        return 0.0 if self.brake is None else self.limits.braking_time(self.brake)

    # ------------------------------------------------------------ reports
    def _late_text(self) -> str:
        if not self.late_ms:
            return 'no deadline zero yet'
        s = sorted(self.late_ms)
        return (f'zero {s[len(s) // 2]:.2f} ms (median), {s[-1]:.2f} ms (max) after the '
                f'deadline, {len(s)} times')

    def _summary(self) -> str:
        return ', '.join(f'{k.replace("_", " ")} {v}' for k, v in self.stats.items()) + \
            f'; {self._late_text()}'

    def publish_diagnostics(self) -> None:
        values = dict(state=self.state, **self.stats,
                      zero_late_ms_last=self.late_ms[-1] if self.late_ms else float('nan'),
                      zero_late_ms_max=max(self.late_ms, default=float('nan')),
                      joint_count=self.out.n or 0, timeout_s=self.timeout_ns / NS)
        self.pub_diag.publish(diagnostics(self.get_clock().now().to_msg(), self.diag_name,
                                          LEVELS[self.state], f'{self.state}: {self.reason}',
                                          values))


def main(args=None) -> int:
    return run(CommandWatchdog, 'command_watchdog', args)


if __name__ == '__main__':
    raise SystemExit(main())
