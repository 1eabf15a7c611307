"""Executing commands the way ros2_control's controllers do, and measuring it.

The mock arm (``nodes/mock_arm.py``) runs two kinds of command; this module
is its ROS-free part. Times are absolute integers in nanoseconds on one clock
(the arm's ROS clock, which is the publishers' clock in a running system);
times relative to a trajectory's start are float seconds.

* A **velocity command** (forward command controller) is held until the next
  one. If it carries an expiry ``e`` (``command_msgs.command_expiry``), any
  part of an integration step ``[a, b]`` that is executed with a nonzero
  velocity after ``e`` is *execution past the expiry*, of length
  ``max(0, b − max(a, e))`` (:func:`seconds_past`).
* A **trajectory** (joint_trajectory_controller) is sampled at absolute time
  ``start + time_from_start``. Over a step ``[a, b]`` the arm moves by the
  trajectory's own travel ``x(b) − x(a)`` (:meth:`ActiveTrajectory.displacement`):

  - with positions: ``x(s) = p(s) − p(t₀)``, ``p`` the cubic Hermite
    interpolation of the points (:func:`core.command.hermite_sample`), so the
    arm travels exactly what the profile travels, offset by where it was;
  - velocities only: ``x(s) = ∫_{t₀}^{s} v``, ``v`` linear between the
    points (exact integral, not a Riemann sum);
  - after the last point ``x`` is constant: the arm holds it, at rest;
  - before the first point (a start in the future, or a first point after
    0): the velocity goes linearly from the arm's velocity when the
    trajectory took over to the first point's (joint_trajectory_controller
    interpolates from the current state to the first point; the mock follows
    the velocity, not absolute positions).

  Motion after the last point is *execution past the end*; zero by
  construction, and counted all the same (:class:`ExecutionCounts`).

* An arm that **cannot change its velocity at once** (acceleration limits
  ``a``, ``core.limits``) executes what its controller commands through
  :func:`ramp_step`: the velocity moves toward the command at most at ``a``,
  and the travel over the step is exact for that ramp. A controller that
  runs at a finite rate (joint_trajectory_controller, forward command
  controllers: the controller manager's ``update_rate``) samples its input
  once per period and holds it (:func:`sample_times`,
  :meth:`ActiveTrajectory.velocity`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from cbf_filter.core.filter.command import hermite_sample
from cbf_filter.core.robot.limits import lagged_velocity

NS = 1_000_000_000


def queue_command(pending, acts_ns: int, cmd) -> None:
    """Queue ``cmd`` to take over at ``acts_ns``: it replaces every command
    queued to take over at or after that time (the newest wins from its
    start on), so ``pending`` stays sorted by takeover time.

    A trajectory stamped ahead thus waits for its stamp while the one in
    force keeps running (joint_trajectory_controller's trajectory replacement
    in ROS 1); a command queued later but starting earlier drops it.

    Args:
        pending: a deque of ``(acts_ns, cmd)``, sorted by ``acts_ns``.
        acts_ns: when ``cmd`` takes over (ns).
        cmd: the command (any object).
    """
    while pending and pending[-1][0] >= acts_ns:
        pending.pop()
    pending.append((acts_ns, cmd))


def seconds_past(a_ns: int, b_ns: int, deadline_ns: int | None) -> float:
    """Length (s) of the part of the step ``[a, b]`` after ``deadline`` (0 if
    there is no deadline)."""
    if deadline_ns is None:
        return 0.0
    return max(0, b_ns - max(a_ns, deadline_ns)) / NS


def ramp_step(v: np.ndarray, target: np.ndarray, acceleration: np.ndarray,
              dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One step ``dt`` of an arm at velocity ``v`` commanded ``target``: the
    velocity moves toward it at most at ``acceleration`` (:func:`lagged_velocity`).

    Returns:
        ``(velocity after the step, travel over it)``, both (n,); the travel is
        exact for the ramp (``v·dt + Δ·(dt − t*/2)``, ``Δ`` the change reached
        at ``t* = |Δ|/a``); ``a = inf`` gives ``(target, target·dt)``.
    """
    v = np.asarray(v, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    v1 = lagged_velocity(v, target, a, dt)
    reach = v1 - v
    t_star = np.divide(np.abs(reach), a, out=np.zeros_like(reach), where=np.isfinite(a))
    return v1, v * dt + reach * (dt - 0.5 * t_star)


def sample_times(a_ns: int, b_ns: int, period_ns: int) -> list[int]:
    """The controller's update times in ``(a, b)``: the multiples of its period
    (its loop on the same clock, at an arbitrary but fixed phase)."""
    first = (a_ns // period_ns + 1) * period_ns
    return list(range(first, b_ns, period_ns))


@dataclass(frozen=True)
class ActiveTrajectory:
    """A trajectory as the controller runs it.

    ``times`` (K,) s from ``start_ns``, increasing; ``positions`` (K, n) or
    None; ``velocities`` (K, n); ``joined_ns``: when it took over from the
    command before it, with the arm at velocity ``v_joined`` (n,)."""

    start_ns: int
    times: np.ndarray
    positions: np.ndarray | None
    velocities: np.ndarray
    joined_ns: int
    v_joined: np.ndarray

    @property
    def end_ns(self) -> int:
        """Absolute time of the last point: from then on the arm is at rest.

        The first nanosecond at which the float relative time reaches the last
        point's (``time_from_start`` as seconds can sit a rounding error above
        its nanoseconds), so that nothing moves from ``end_ns`` on."""
        end = self.start_ns + math.ceil(float(self.times[-1]) * NS)
        while self._rel(end) < self.times[-1]:
            end += 1
        return end

    def _rel(self, t_ns: int) -> float:
        return (t_ns - self.start_ns) / NS

    def _offset(self, s: float) -> np.ndarray:
        """``x(s)``: travel from the first point to ``s`` (clamped to the points)."""
        t, V = self.times, self.velocities
        s = min(max(s, float(t[0])), float(t[-1]))
        if self.positions is not None:
            p, _ = hermite_sample(t, self.positions, V, s)
            return p - self.positions[0]
        h = np.diff(t)
        cum = np.vstack([np.zeros(V.shape[1]),
                         np.cumsum(0.5 * (V[:-1] + V[1:]) * h[:, None], axis=0)])
        k = min(int(np.searchsorted(t, s, side='right')) - 1, len(t) - 2)
        if k < 0:  # a single point
            return np.zeros(V.shape[1])
        tau = s - t[k]
        return cum[k] + V[k] * tau + (V[k + 1] - V[k]) * tau ** 2 / (2.0 * h[k])

    def _before_first(self, x: float, y: float) -> np.ndarray:
        """Travel over ``[x, y]`` inside the lead-in from ``joined`` to the first point."""
        s_a, t0 = self._rel(self.joined_ns), float(self.times[0])
        x, y = max(x, s_a), min(y, t0)
        if y <= x:
            return np.zeros(self.velocities.shape[1])
        span, v0, v1 = t0 - s_a, self.v_joined, self.velocities[0]

        def g(s: float) -> np.ndarray:  # ∫ of the linear lead-in velocity from s_a to s
            tau = s - s_a
            return v0 * tau + (v1 - v0) * tau ** 2 / (2.0 * span)
        return g(y) - g(x)

    def velocity(self, t_ns: int) -> np.ndarray:
        """The trajectory's velocity at ``t_ns`` (what a controller with a
        velocity command interface and no position gains commands): the
        lead-in before the first point, zero after the last."""
        s, t0 = self._rel(max(t_ns, self.joined_ns)), float(self.times[0])
        if s < t0:
            s_a = self._rel(self.joined_ns)
            w = (s - s_a) / (t0 - s_a) if t0 > s_a else 1.0
            return self.v_joined + w * (self.velocities[0] - self.v_joined)
        return hermite_sample(self.times, self.positions, self.velocities, s)[1]

    def displacement(self, a_ns: int, b_ns: int) -> np.ndarray:
        """Joint travel (rad) over the step ``[a, b]``; nothing before ``joined``.

        Args:
            a_ns, b_ns: the step's ends (absolute, ns), ``a ≤ b``.
        Returns:
            ``x(b) − x(a)`` plus the lead-in's share, (n,).
        """
        x, y = self._rel(max(a_ns, self.joined_ns)), self._rel(b_ns)
        if y <= x:
            return np.zeros(self.velocities.shape[1])
        return self._before_first(x, y) + self._offset(y) - self._offset(x)


@dataclass
class ExecutionCounts:
    """What the arm executed, for ``~/execution`` (field order = layout order).

    ``*_past_expiry``: a velocity command executed with a nonzero velocity
    after the expiry it carried; ``*_past_end``: trajectory motion after its
    last point. ``velocity_longest_past_expiry``: the longest such execution
    of one command (s)."""

    steps: int = 0
    seconds: float = 0.0
    velocity_commands: int = 0
    velocity_refused: int = 0      # wrong length
    velocity_dropped: int = 0      # a NaN/Inf value: the previous command kept running
    velocity_timeouts: int = 0     # nonzero commands stopped by command_timeout
    velocity_steps_past_expiry: int = 0
    velocity_seconds_past_expiry: float = 0.0
    velocity_longest_past_expiry: float = 0.0
    velocity_steps_without_expiry: int = 0  # nonzero, from a command carrying no expiry
    trajectories: int = 0
    trajectories_rejected: int = 0
    trajectory_steps_past_end: int = 0
    trajectory_seconds_past_end: float = 0.0
    peak_commanded_acceleration: float = 0.0  # rad/s²: max_j |Δ command_j| / Δt
    peak_acceleration: float = 0.0  # rad/s²: what the arm executed (at most its limits)
    peak_velocity_lag: float = 0.0  # rad/s: max_j |command_j − velocity_j| after a step
    last_trajectory_start: float = 0.0  # s (the arm's clock): the newest trajectory's start
    # s: the longest a trajectory arrived after its start (the controller joins it mid-way)
    trajectory_latest_join: float = 0.0
    _current_past: float = field(default=0.0, repr=False)  # this command's past-expiry time

    @classmethod
    def labels(cls) -> list[str]:
        return [f.name for f in fields(cls) if not f.name.startswith('_')]

    def values(self) -> list[float]:
        return [float(getattr(self, name)) for name in self.labels()]

    def new_velocity_command(self) -> None:
        self.velocity_commands += 1
        self._current_past = 0.0

    def velocity_segment(self, a_ns: int, b_ns: int, moving: bool,
                         expiry_ns: int | None) -> set[str]:
        """Account one segment ``[a, b]`` of a velocity command (``moving``: a
        nonzero velocity was executed); returns the step flags it raises
        (``'past_expiry'``, ``'without_expiry'``) for :meth:`end_step`."""
        if not moving:
            return set()
        if expiry_ns is None:
            return {'without_expiry'}
        late = seconds_past(a_ns, b_ns, expiry_ns)
        if late <= 0.0:
            return set()
        self.velocity_seconds_past_expiry += late
        self._current_past += late
        self.velocity_longest_past_expiry = max(self.velocity_longest_past_expiry,
                                                self._current_past)
        return {'past_expiry'}

    def command_change(self, du: np.ndarray, dt: float) -> None:
        """The command changed by ``du`` (n,) over ``dt`` s (one controller
        period, one integration step, or between two velocity commands)."""
        if dt > 0 and du.size:
            self.peak_commanded_acceleration = max(self.peak_commanded_acceleration,
                                                   float(np.max(np.abs(du))) / dt)

    def executed(self, dv: np.ndarray, dt: float, lag: np.ndarray) -> None:
        """One step of the arm: velocity change ``dv`` over ``dt``; ``lag``
        the command less the velocity after it."""
        if dt > 0 and dv.size:
            self.peak_acceleration = max(self.peak_acceleration, float(np.max(np.abs(dv))) / dt)
            self.peak_velocity_lag = max(self.peak_velocity_lag, float(np.max(np.abs(lag))))

    def moved_past_end(self, a_ns: int, b_ns: int, end_ns: int, moved: bool) -> set[str]:
        """A step ``[a, b]`` of an arm that moved (``moved``) while a trajectory
        ending at ``end_ns`` was in force: ``{'past_end'}`` when it moved after it."""
        late = seconds_past(a_ns, b_ns, end_ns)
        if late <= 0.0 or not moved:
            return set()
        self.trajectory_seconds_past_end += late
        return {'past_end'}

    def trajectory_segment(self, traj: ActiveTrajectory, a_ns: int, b_ns: int) -> set[str]:
        """Account one trajectory segment: ``{'past_end'}`` if it moved after the end."""
        late = seconds_past(a_ns, b_ns, traj.end_ns)
        if late <= 0.0 or not np.any(traj.displacement(max(a_ns, traj.end_ns), b_ns)):
            return set()
        self.trajectory_seconds_past_end += late
        return {'past_end'}

    def end_step(self, dt: float, flags: set[str]) -> None:
        """One integration step of ``dt`` s is done; each raised flag counts it once."""
        self.steps += 1
        self.seconds += dt
        self.velocity_steps_past_expiry += 'past_expiry' in flags
        self.velocity_steps_without_expiry += 'without_expiry' in flags
        self.trajectory_steps_past_end += 'past_end' in flags

    def summary(self) -> str:
        """One line for the exit log."""
        return (f'{self.steps} steps ({self.seconds:.1f} s); velocity commands: '
                f'{self.velocity_commands} executed, past their expiry '
                f'{self.velocity_steps_past_expiry} steps ({self.velocity_seconds_past_expiry:.3f} '
                f's, longest {self.velocity_longest_past_expiry:.3f} s), '
                f'{self.velocity_steps_without_expiry} steps without an expiry, '
                f'{self.velocity_refused} refused (length), {self.velocity_dropped} dropped (NaN), '
                f'{self.velocity_timeouts} stopped by command_timeout; trajectories: '
                f'{self.trajectories} accepted, {self.trajectories_rejected} rejected, past their '
                f'end {self.trajectory_steps_past_end} steps '
                f'({self.trajectory_seconds_past_end:.3f} s); peak commanded acceleration '
                f'{self.peak_commanded_acceleration:.3g} rad/s², executed '
                f'{self.peak_acceleration:.3g} rad/s², velocity lag {self.peak_velocity_lag:.3g} '
                'rad/s')
