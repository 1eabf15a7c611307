"""mock_arm: a kinematic arm (q̇ = u) standing in for a velocity-controlled driver.

Subscribes ``/forward_velocity_controller/commands`` (Float64MultiArray, one
velocity per joint), applies an optional command latency and first-order
velocity lag, clamps to the URDF velocity and position limits, stops when
the command goes stale, and publishes ``joint_states`` at ``rate_hz``
(optionally with measurement noise on the positions).
"""
from __future__ import annotations

import collections
import math
import time

import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cbf_filter.nodes.convert import InputError, command_vector
from cbf_filter.nodes.params import (Param, StartupError, Throttle, declare, load_scene_param,
                                     robot_params, run)
from cbf_filter.nodes.robot_source import start_robot

PARAMS = (
    *robot_params('Joint order of commands and joint_states; empty = the URDF\'s movable '
                 'joints'),
    Param('scene_file', '', 'Scene name or YAML path whose start is the initial '
          'configuration (when initial_positions is empty)'),
    Param('initial_positions', [], 'Start configuration, one per joint; empty = scene start '
          'or zeros (clamped to the limits)', unit='rad', array=float),
    Param('rate_hz', 100.0, 'Integration and joint_states rate', 'Hz', 1.0, 2000.0),
    Param('lag_tau', 0.0, 'First-order velocity lag time constant; 0 = none', 's', 0.0, 10.0),
    Param('noise_std', 0.0, 'Gaussian noise on the published positions', 'rad', 0.0, 1.0),
    Param('latency', 0.0, 'Delay before a received command acts', 's', 0.0, 1.0),
    Param('command_timeout', 0.1, 'Stop when the newest command is older than this', 's',
          0.0, 10.0, open_lo=True),
    Param('seed', 0, 'Noise seed', '', 0, 2**31 - 1),
)


class MockArm(Node):
    def __init__(self) -> None:
        super().__init__('mock_arm')
        self.p = declare(self, PARAMS)
        start_robot(self, self.p, self._start)

    def _start(self, robot) -> None:
        p, self.robot, n = self.p, robot, robot.n
        self.q = self._initial(p)
        self.v = np.zeros(n)
        self.pending: collections.deque = collections.deque()  # (t_receive, u)
        self.u, self.u_time = np.zeros(n), -math.inf
        self.rng = np.random.default_rng(p['seed'])
        self.warn = Throttle(self.get_logger())
        self.pub = self.create_publisher(JointState, 'joint_states', 10)
        self.create_subscription(Float64MultiArray, '/forward_velocity_controller/commands',
                                 self.on_command, 10)
        self.last = time.monotonic()
        self.create_timer(1.0 / p['rate_hz'], self.tick)
        self.get_logger().info(f'mock_arm: {n} joints at {p["rate_hz"]:g} Hz, '
                               f'q0 = {np.round(self.q, 3).tolist()}')

    def _initial(self, p) -> np.ndarray:
        n, names = self.robot.n, self.robot.joint_names
        q0 = np.asarray(p['initial_positions'], dtype=float)
        if q0.size == 0:
            scene = load_scene_param(p['scene_file'])
            q0 = np.zeros(n)
            if scene.start is not None:
                order = scene.joints or names
                if len(order) != len(scene.start):
                    raise StartupError(f"scene '{scene.name}': start has {len(scene.start)} "
                                       f'values for {len(order)} joints')
                start = dict(zip(order, np.asarray(scene.start, dtype=float)))
                q0 = np.array([start.get(j, 0.0) for j in names])
        if q0.size != n:
            raise StartupError(f"parameter 'initial_positions' has {q0.size} values, "
                               f'expected {n} ({", ".join(names)})')
        return self.robot.clamp_positions(q0)

    def on_command(self, msg: Float64MultiArray) -> None:
        try:
            u = command_vector(msg, self.robot.n, 'velocity command')
        except InputError as exc:
            self.warn.warn('command', f'refused: {exc}; stopping')
            u = np.zeros(self.robot.n)
        self.pending.append((time.monotonic(), u))

    def tick(self) -> None:
        now = time.monotonic()
        dt = min(now - self.last, 5.0 / self.p['rate_hz'])
        self.last = now
        while self.pending and self.pending[0][0] <= now - self.p['latency']:
            self.u_time, self.u = self.pending.popleft()
        target = self.u
        if now - self.p['latency'] - self.u_time > self.p['command_timeout']:
            target = np.zeros(self.robot.n)
        vmax = self.robot.velocity
        target = np.clip(target, -vmax, vmax)
        tau = self.p['lag_tau']
        a = 1.0 if tau <= 0 else 1.0 - math.exp(-dt / tau)
        self.v = np.clip(self.v + a * (target - self.v), -vmax, vmax)
        q = self.q + self.v * dt
        clamped = self.robot.clamp_positions(q)
        self.v[clamped != q] = 0.0  # at a position limit the joint stops
        self.q = clamped
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.robot.joint_names)
        noise = self.rng.normal(0.0, self.p['noise_std'], self.robot.n) \
            if self.p['noise_std'] > 0 else 0.0
        msg.position = (self.q + noise).tolist()
        msg.velocity = self.v.tolist()
        self.pub.publish(msg)


def main(args=None) -> int:
    return run(MockArm, 'mock_arm', args)


if __name__ == '__main__':
    raise SystemExit(main())
