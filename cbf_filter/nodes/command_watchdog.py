"""command_watchdog: zero velocity when the filter goes quiet.

Forwards ``filter_node/filtered_command`` to
``forward_velocity_controller/commands`` (Float64MultiArray, one velocity per
joint) as it arrives, and publishes zero velocity at ``rate_hz`` whenever no
valid command has arrived for ``timeout`` s: a filter that was killed, crashed
or lost its network leaves the arm at zero, not at its last command (which
ros2_control's forward command controllers hold). A command with a wrong
length or a NaN/Inf is replaced by zero. Run it next to the driver (the same
host, supervised): it protects against the filter going away, not against
itself going away.
"""
from __future__ import annotations

import math
import time

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from cbf_filter.nodes.convert import InputError, command_vector, float_array
from cbf_filter.nodes.params import Param, Throttle, ZeroOnExit, declare, run

PARAMS = (
    Param('timeout', 0.1, 'Publish zero velocity when the newest valid command is older '
          'than this', 's', 0.0, 10.0, open_lo=True),
    Param('rate_hz', 100.0, 'Rate of the age check, and of the zero commands while the '
          'input is quiet', 'Hz', 1.0, 1000.0),
    Param('joint_count', 0, 'Values per command; 0 = the length of the first command (no '
          'zeros before it)', '', 0, 1000),
)


class CommandWatchdog(Node):
    def __init__(self) -> None:
        super().__init__('command_watchdog')
        p = declare(self, PARAMS)
        self.timeout, self.rate = p['timeout'], p['rate_hz']
        self.out = ZeroOnExit(self, 'forward_velocity_controller/commands',
                              p['joint_count'] or None)
        self.last = -math.inf  # arrival of the newest valid command (steady clock)
        self.quiet = True
        self.warn = Throttle(self.get_logger())
        self.create_subscription(Float64MultiArray, 'filter_node/filtered_command',
                                 self.on_command, 10)
        self.create_timer(1.0 / self.rate, self.tick)
        sub = self.resolve_topic_name('filter_node/filtered_command')
        self.get_logger().info(
            f'forwarding {sub} to {self.out.pub.topic_name}; zero velocity after '
            f'{self.timeout:g} s without a valid command'
            + (f' ({self.out.n} joints)' if self.out.n else ''))

    def close(self) -> None:
        """On the way out (see params.run): zero velocity, the last command."""
        self.out.stop()

    def on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = command_vector(msg, self.out.n or len(msg.data) or 1, 'filtered command')
        except InputError as exc:
            self.last, self.quiet = -math.inf, True
            self.warn.warn('input', f'refused: {exc}; publishing zero velocity')
            if self.out.n:
                self.out.publish(float_array([0.0] * self.out.n))
            return
        if self.out.n is None:
            self.out.n = u.size
        if self.quiet:
            self.get_logger().warning('command arrived: forwarding')
        self.last, self.quiet = time.monotonic(), False
        self.out.publish(float_array(u))

    def tick(self) -> None:
        age = time.monotonic() - self.last
        if self.out.n is None or age <= self.timeout:
            return
        if not self.quiet:
            self.quiet = True
            self.get_logger().warning(
                f'no valid command for {age * 1e3:.0f} ms (timeout {self.timeout * 1e3:g} ms): '
                f'publishing zero velocity at {self.rate:g} Hz')
        self.out.publish(float_array([0.0] * self.out.n))


def main(args=None) -> int:
    return run(CommandWatchdog, 'command_watchdog', args)


if __name__ == '__main__':
    raise SystemExit(main())
