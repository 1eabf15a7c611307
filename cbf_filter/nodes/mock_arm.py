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
  the trajectory's own travel (core/filter/execution.py).

Whichever input arrived last is in force. Per step: optional command latency,
the URDF velocity limits, a first-order velocity lag, the joint acceleration
limits (``arm_acceleration``, by default the robot's: ``joint_limits_file`` /
``acceleration_limits``; the velocity ramps toward the command, exact travel),
integration and the position limits; ``joint_states`` at ``rate_hz`` with the
velocity the arm really has (optional noise on the positions). With
``controller_rate_hz`` the controller samples its input once per period and
holds it, as ros2_control's controllers do at the controller manager's
``update_rate``. Without either, a trajectory is travelled exactly.
``~/execution`` counts what was executed, in particular velocity commands
executed past the expiry they carry, trajectory motion past the end and the
peak commanded and executed accelerations; the same counts are in the exit
log line.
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

from cbf_filter.core.filter.execution import (NS, ActiveTrajectory, ExecutionCounts, queue_command,
                                       ramp_step, sample_times)
from cbf_filter.nodes.command_msgs import command_expiry, trajectory_arrays
from cbf_filter.nodes.inputs import InputError, command_vector
from cbf_filter.nodes.status import float_array
from cbf_filter.nodes.params import Param, StartupError, declare
from cbf_filter.nodes.process import run
from cbf_filter.nodes.robot_config import (limit_params, load_limits, load_scene_param,
                                           robot_params)
from cbf_filter.nodes.throttle import Throttle
from cbf_filter.nodes.robot_source import start_robot

if TYPE_CHECKING:
    from cbf_filter.core.robot.model import Robot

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
    *limit_params(),
    Param('arm_acceleration', [], "The arm's joint acceleration limits: one value or one per "
          "joint; empty = the robot's (joint_limits_file, acceleration_limits); [0.0] = none "
          '(the velocity changes at once)', 'rad/s^2', array=float),
)
#: The step (ns) at which a continuous controller (controller_rate_hz 0)
#: follows a trajectory through acceleration limits.
CONTINUOUS_STEP_NS = 1_000_000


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
        self.accel = np.zeros(0)  # the arm's acceleration limits (inf: none)
        rate = p['controller_rate_hz']
        self.period_ns = int(round(NS / rate)) if rate > 0 else 0  # the controller's period
        self.held = np.zeros(0)  # what the controller commands (held between its updates)
        self.step_cmd: np.ndarray | None = None  # a trajectory's velocity at the last step
        start_robot(self, p, self._start)

    def _start(self, robot) -> None:
        p, self.robot, n = self.p, robot, robot.n
        self.q = self._initial(p)
        self.v, self.held = np.zeros(n), np.zeros(n)
        self.accel = self._acceleration(p)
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
                               f'{VELOCITY_TOPIC} and {TRAJECTORY_TOPIC}; '
                               + self._model_text())

    def _acceleration(self, p) -> np.ndarray:
        """``arm_acceleration``, else the robot's limits (inf: none)."""
        names = self.robot.joint_names
        own = list(p['arm_acceleration'])
        if own == [0.0]:
            return np.full(len(names), np.inf)
        limits = load_limits({**p, 'acceleration_limits': own} if own else p, names)
        return np.array(limits.acceleration, dtype=float)

    def _model_text(self) -> str:
        acc = ('velocity changes at once' if not np.any(np.isfinite(self.accel)) else
               f'acceleration limits {np.round(self.accel, 3).tolist()} rad/s²')
        rate = (f'the controller samples at {NS / self.period_ns:g} Hz' if self.period_ns
                else 'the controller follows continuously')
        return f'{acc}, {rate}'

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
            if not self.period_ns:  # a continuous controller: the change between commands
                self._velocity_change(cmd)
            self.mode = cmd
            return
        start, t, P, V = cmd
        traj = ActiveTrajectory(start or at_ns, t, P, V, at_ns, self.v.copy())
        if start and traj.end_ns < at_ns:
            return self._reject('late', f'trajectory on {TRAJECTORY_TOPIC}: starts at '
                                f'{start / NS:.3f} s and ends '
                                f'{(at_ns - traj.end_ns) / 1e6:.1f} ms before it arrived')
        self.counts.trajectories += 1
        self.counts.last_trajectory_start = traj.start_ns / NS
        if start and at_ns > traj.start_ns:
            self.counts.trajectory_latest_join = max(self.counts.trajectory_latest_join,
                                                     (at_ns - traj.start_ns) / NS)
        self.mode = traj

    def _velocity_change(self, cmd: VelocityCommand) -> None:
        """The commanded acceleration of a new velocity command: its change from
        the one before over the time between their starts (their expiries when
        both carry one: the filter's ticks, without the transport's jitter)."""
        old = self.mode
        if not isinstance(old, VelocityCommand):
            return
        if cmd.expiry_ns is not None and old.expiry_ns is not None:
            dt = (cmd.expiry_ns - old.expiry_ns) / NS
        else:
            dt = (cmd.since_ns - old.since_ns) / NS
        self.counts.command_change(cmd.u - (0 * old.u if old.timed_out else old.u), dt)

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
            self._trajectory_change(t1, (t1 - t0) / NS)
        self._publish_state(t1)

    def _trajectory_change(self, t: int, dt: float) -> None:
        """A continuous controller's commanded acceleration on a trajectory:
        its velocity at the end of each step against the step before."""
        if self.period_ns or not isinstance(self.mode, ActiveTrajectory):
            self.step_cmd = None
            return
        v = self.mode.velocity(t)
        if self.step_cmd is not None:
            self.counts.command_change(v - self.step_cmd, dt)
        self.step_cmd = v

    def _run(self, a: int, b: int) -> set[str]:
        """Execute the command in force over ``[a, b]``; the step flags it raises."""
        if b <= a:
            return set()
        dt, mode = (b - a) / NS, self.mode
        if isinstance(mode, ActiveTrajectory) and self._exact():
            # the exact travel over the segment, whatever its length
            flags = self.counts.trajectory_segment(mode, a, b)
            self.held = mode.displacement(a, b) / dt
            self._integrate(self.held, dt)
            return flags
        flags = set()
        if isinstance(mode, VelocityCommand):
            if self.timeout_ns and b - mode.since_ns > self.timeout_ns:
                if not mode.timed_out and np.any(mode.u):
                    self.counts.velocity_timeouts += 1
                mode.timed_out = True
            elif not mode.timed_out:
                moving = bool(np.any(mode.u))
                flags = self.counts.velocity_segment(a, b, moving, mode.expiry_ns)
        for x, y in self._pieces(a, b, isinstance(mode, ActiveTrajectory)):
            if self.period_ns == 0 or x % self.period_ns == 0:
                self._sample(mode, x)
            moved = self._integrate(self.held, min((y - x) / NS, self.cap_s))
            if isinstance(mode, ActiveTrajectory):
                flags |= self.counts.moved_past_end(x, y, mode.end_ns, moved)
        return flags

    def _exact(self) -> bool:
        """Trajectories are travelled exactly (no sampling, no acceleration limits)."""
        return self.period_ns == 0 and not np.any(np.isfinite(self.accel))

    def _pieces(self, a: int, b: int, trajectory: bool) -> list[tuple[int, int]]:
        """``[a, b]`` split where the controller updates (``controller_rate_hz``),
        or (a continuous controller following a trajectory) every millisecond."""
        if self.period_ns:
            cuts = sample_times(a, b, self.period_ns)
        elif trajectory:
            cuts = list(range(a + CONTINUOUS_STEP_NS, b, CONTINUOUS_STEP_NS))
        else:
            cuts = []
        edges = [a, *cuts, b]
        return list(zip(edges[:-1], edges[1:]))

    def _sample(self, mode, t: int) -> None:
        """The controller's update at ``t``: what it commands until its next."""
        if isinstance(mode, ActiveTrajectory):
            target = mode.velocity(t)
        elif isinstance(mode, VelocityCommand) and not mode.timed_out:
            target = mode.u
        else:
            target = np.zeros(self.robot.n)
        target = np.clip(target, -self.robot.velocity, self.robot.velocity)
        if self.period_ns:  # (a continuous controller's: per step, in tick)
            self.counts.command_change(target - self.held, self.period_ns / NS)
        self.held = target

    def _integrate(self, target: np.ndarray, dt: float) -> bool:
        """Velocity limits, lag ``v += (1 − e^(−dt/τ))(target − v)``, the
        acceleration limits (:func:`ramp_step`: exact travel), ``q += travel``,
        position limits (a joint at a limit stops). True when the arm moved."""
        vmax, tau = self.robot.velocity, self.p['lag_tau']
        target = np.clip(target, -vmax, vmax)
        a = 1.0 if tau <= 0 else 1.0 - np.exp(-dt / tau)
        v0 = self.v
        v, travel = ramp_step(v0, v0 + a * (target - v0), self.accel, dt)
        self.v = np.clip(v, -vmax, vmax)
        self.counts.executed(self.v - v0, dt, target - self.v)
        q = self.q + travel
        clamped = self.robot.clamp_positions(q)
        self.v[clamped != q] = 0.0
        moved = bool(np.any(clamped != self.q))
        self.q = clamped
        return moved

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
