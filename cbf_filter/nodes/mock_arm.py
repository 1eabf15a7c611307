"""mock_arm: a kinematic arm standing in for a driver behind ros2_control.

Two command inputs, with the semantics of the controllers they are named after
(the details, and where the mock differs, are in docs/ros-interface.md):

* ``/forward_velocity_controller/commands`` (Float64MultiArray, one velocity
  per joint), as a forward command controller: the last valid command is
  executed until another arrives. A message with a NaN/Inf is dropped (the
  previous command keeps running); one of the wrong length is refused and
  logged once (a real controller manager deactivates the controller). The
  ``command_timeout`` parameter is a driver-side stand-in, not controller
  behaviour (0 = off).
* ``/joint_trajectory_controller/joint_trajectory`` (JointTrajectory), as
  joint_trajectory_controller: joints mapped by name, a new trajectory
  replaces the one before from its ``header.stamp`` on (stamped ahead, it
  waits for its stamp while the one in force keeps running; stamp 0: on
  arrival), a trajectory that ends in the past when it arrives is rejected,
  and after the last point the arm holds it at rest. The arm travels exactly
  the trajectory's own travel (core/execution.py).

Whichever input arrived last is in force. Per step: optional command latency,
the URDF velocity limits, a first-order velocity lag, integration and the
position limits; ``joint_states`` at ``rate_hz`` (optional noise on the
positions). ``~/execution`` counts what was executed, in particular velocity
commands executed past the expiry they carry, and trajectory motion past the
end; the same counts are in the exit log line.
"""
from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from cbf_filter.core.execution import NS, ActiveTrajectory, ExecutionCounts, queue_command
from cbf_filter.nodes.command_msgs import command_expiry, trajectory_arrays
from cbf_filter.nodes.convert import InputError, command_vector, float_array
from cbf_filter.nodes.params import Param, StartupError, declare
from cbf_filter.nodes.process import run
from cbf_filter.nodes.robot_config import load_scene_param, robot_params
from cbf_filter.nodes.throttle import Throttle
from cbf_filter.nodes.robot_source import start_robot

if TYPE_CHECKING:
    from cbf_filter.core.robot import Robot

VELOCITY_TOPIC = '/forward_velocity_controller/commands'
TRAJECTORY_TOPIC = '/joint_trajectory_controller/joint_trajectory'
#: joint_trajectory_controller's test for a nonzero velocity at the last point
#: (``std::numeric_limits<float>::epsilon()``).
REST_EPS = float(np.finfo(np.float32).eps)
#: ``~/execution``: reliable and transient local, so a late reader gets the latest.
EXECUTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)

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
    Param('latency', 0.0, 'Delay before a received command or trajectory acts', 's', 0.0, 1.0),
    Param('command_timeout', 0.1, 'Driver-side stand-in: stop a velocity command older than '
          'this (a forward command controller holds it); 0 = hold it, as the controller does; '
          'trajectories are not affected', 's', 0.0, 10.0),
    Param('execution_rate_hz', 10.0, 'Rate of ~/execution (also sent on the way out)', 'Hz',
          0.1, 100.0),
    Param('seed', 0, 'Noise seed', '', 0, 2**31 - 1),
)


@dataclass
class VelocityCommand:
    """The velocity command in force: acting since ``since_ns``, valid until
    ``expiry_ns`` (None: it carries no expiry)."""

    u: np.ndarray
    since_ns: int
    expiry_ns: int | None
    timed_out: bool = False


class MockArm(Node):
    def __init__(self) -> None:
        super().__init__('mock_arm')
        self.p = p = declare(self, PARAMS)
        self.latency_ns = int(round(p['latency'] * NS))
        self.timeout_ns = int(round(p['command_timeout'] * NS))
        self.cap_s = 5.0 / p['rate_hz']  # longest velocity step after a stall of this process
        self.pending: collections.deque = collections.deque()  # (acts at [ns], command)
        self.mode: VelocityCommand | ActiveTrajectory | None = None
        self.logged: set[str] = set()
        self.rng = np.random.default_rng(p['seed'])
        self.warn = Throttle(self.get_logger())
        # Set by _start once the robot is known (from the parameters or the topics).
        self.robot: Robot | None = None
        self.q = self.v = np.zeros(0)  # joint positions and velocities, robot.n each
        self.counts: ExecutionCounts | None = None
        self.pub: Publisher | None = None
        self.exec_pub: Publisher | None = None
        self.last_ns = 0  # node time [ns] up to which the arm has been integrated
        start_robot(self, p, self._start)

    def _start(self, robot) -> None:
        p, self.robot, n = self.p, robot, robot.n
        self.q = self._initial(p)
        self.v = np.zeros(n)
        self.counts = ExecutionCounts()
        self.pub = self.create_publisher(JointState, 'joint_states', 10)
        self.exec_pub = self.create_publisher(Float64MultiArray, '~/execution', EXECUTION_QOS)
        self.create_subscription(Float64MultiArray, VELOCITY_TOPIC, self.on_command, 10)
        self.create_subscription(JointTrajectory, TRAJECTORY_TOPIC, self.on_trajectory, 10)
        self.last_ns = self._now()
        self.create_timer(1.0 / p['rate_hz'], self.tick)
        self.create_timer(1.0 / p['execution_rate_hz'], self.publish_execution)
        self.get_logger().info(f'mock_arm: {n} joints at {p["rate_hz"]:g} Hz, '
                               f'q0 = {np.round(self.q, 3).tolist()}; commands on '
                               f'{VELOCITY_TOPIC} and {TRAJECTORY_TOPIC}')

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

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _once(self, kind: str, message: str) -> None:
        """Log the first problem of a kind; the later ones are only counted."""
        if kind not in self.logged:
            self.logged.add(kind)
            self.get_logger().error(message + ' (logged once; ~/execution counts them)')

    # ------------------------------------------------------------ inputs
    def on_command(self, msg: Float64MultiArray) -> None:
        now, n = self._now(), self.robot.n
        try:
            u = command_vector(msg, n, f'velocity command on {VELOCITY_TOPIC}')
        except InputError as exc:
            if len(msg.data) != n:
                self.counts.velocity_refused += 1
                self._once('length', f'{exc}: refused, the previous command keeps running (a '
                           'real controller manager deactivates a forward command controller '
                           'whose update fails on the length)')
            else:
                self.counts.velocity_dropped += 1
                self._once('nan', f'{exc}: dropped, the previous command keeps running')
            return
        acts = now + self.latency_ns
        queue_command(self.pending, acts, VelocityCommand(u, acts, command_expiry(msg)))

    def on_trajectory(self, msg: JointTrajectory) -> None:
        now = self._now()
        try:
            cmd = self._check_trajectory(msg)
        except InputError as exc:
            return self._reject('invalid', str(exc))
        # Stamped ahead: the one in force runs until the stamp, then this one.
        queue_command(self.pending, max(now + self.latency_ns, cmd[0]), cmd)

    def _reject(self, kind: str, why: str) -> None:
        self.counts.trajectories_rejected += 1
        self.warn.warn(f'trajectory {kind}', f'{why}: rejected, the previous command continues')

    def _check_trajectory(self, msg: JointTrajectory) -> tuple:
        """joint_trajectory_controller's checks (jazzy, default parameters) that
        need no clock; :meth:`_activate` does the one that does."""
        what = f'trajectory on {TRAJECTORY_TOPIC}'
        names = list(self.robot.joint_names)
        extra = [j for j in msg.joint_names if j not in names]
        if extra:
            raise InputError(f"{what}: joint {extra[0]!r} is not one of the arm's joints")
        start, t, P, V = trajectory_arrays(msg, names, what)
        moving = np.flatnonzero(np.abs(V[-1]) > REST_EPS)
        if moving.size:
            j = moving[0]
            raise InputError(f'{what}: the last point has velocity {V[-1][j]:.6g} on '
                             f"{names[j]!r} (a trajectory must end at rest)")
        return start, t, P, V

    def _activate(self, at_ns: int, cmd) -> None:
        """The command takes over at ``at_ns`` (its arrival, after the latency)."""
        if isinstance(cmd, VelocityCommand):
            self.counts.new_velocity_command()
            self.mode = cmd
            return
        start, t, P, V = cmd
        traj = ActiveTrajectory(start or at_ns, t, P, V, at_ns, self.v.copy())
        if start and traj.end_ns < at_ns:
            return self._reject('late', f'trajectory on {TRAJECTORY_TOPIC}: starts at '
                                f'{start / NS:.3f} s and ends '
                                f'{(at_ns - traj.end_ns) / 1e6:.1f} ms before it arrived')
        self.counts.trajectories += 1
        self.mode = traj

    # ------------------------------------------------------------ motion
    def tick(self) -> None:
        """One integration step ``[last, now]``, split where commands take over."""
        t1 = self._now()
        t0, self.last_ns = self.last_ns, max(t1, self.last_ns)
        if t1 > t0:
            flags, a = set(), t0
            while self.pending and self.pending[0][0] <= t1:
                at, cmd = self.pending.popleft()
                b = min(max(at, a), t1)
                flags |= self._run(a, b)
                self._activate(b, cmd)
                a = b
            flags |= self._run(a, t1)
            self.counts.end_step((t1 - t0) / NS, flags)
        self._publish_state(t1)

    def _run(self, a: int, b: int) -> set[str]:
        """Execute the command in force over ``[a, b]``; the step flags it raises."""
        if b <= a:
            return set()
        dt, mode = (b - a) / NS, self.mode
        if isinstance(mode, ActiveTrajectory):
            # the exact travel over the segment, whatever its length
            flags = self.counts.trajectory_segment(mode, a, b)
            self._integrate(mode.displacement(a, b) / dt, dt)
            return flags
        target, flags = np.zeros(self.robot.n), set()
        if mode is not None and self.timeout_ns and b - mode.since_ns > self.timeout_ns:
            if not mode.timed_out and np.any(mode.u):
                self.counts.velocity_timeouts += 1
            mode.timed_out = True
        elif mode is not None:
            target = np.clip(mode.u, -self.robot.velocity, self.robot.velocity)
            flags = self.counts.velocity_segment(a, b, bool(np.any(target)), mode.expiry_ns)
        self._integrate(target, min(dt, self.cap_s))
        return flags

    def _integrate(self, target: np.ndarray, dt: float) -> None:
        """Velocity limits, lag ``v += (1 − e^(−dt/τ))(target − v)``, ``q += v dt``,
        position limits (a joint at a limit stops)."""
        vmax, tau = self.robot.velocity, self.p['lag_tau']
        target = np.clip(target, -vmax, vmax)
        a = 1.0 if tau <= 0 else 1.0 - np.exp(-dt / tau)
        self.v = np.clip(self.v + a * (target - self.v), -vmax, vmax)
        q = self.q + self.v * dt
        clamped = self.robot.clamp_positions(q)
        self.v[clamped != q] = 0.0
        self.q = clamped

    # ------------------------------------------------------------ outputs
    def _publish_state(self, t_ns: int) -> None:
        msg = JointState()
        msg.header.stamp = Time(nanoseconds=t_ns).to_msg()
        msg.name = list(self.robot.joint_names)
        noise = self.rng.normal(0.0, self.p['noise_std'], self.robot.n) \
            if self.p['noise_std'] > 0 else 0.0
        msg.position = (self.q + noise).tolist()
        msg.velocity = self.v.tolist()
        self.pub.publish(msg)

    def publish_execution(self) -> None:
        self.exec_pub.publish(float_array(self.counts.values(), ExecutionCounts.labels()))

    def close(self) -> None:
        """On the way out (see process.run): the counts, published and logged."""
        if self.counts is None:
            return
        self.publish_execution()
        self.get_logger().info(f'mock_arm: exiting: {self.counts.summary()}')


def main(args=None) -> int:
    return run(MockArm, 'mock_arm', args)


if __name__ == '__main__':
    raise SystemExit(main())
