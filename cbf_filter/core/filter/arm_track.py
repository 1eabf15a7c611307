"""What the filter knows, from tick to tick, of the motion it commanded.

:class:`ArmTrack` keeps the commands sent (the last one, and on the
trajectory route the :class:`~.command.CommandPlan` of the trajectories),
and per tick the velocity the tick's command starts from and the rate box
around it:

* the centre ``v₀``: on the trajectory route with acceleration limits the
  plan's velocity at the command's start (the controller executes the plan,
  and the new trajectory ramps in from there); otherwise the measured
  velocity advanced toward the last command over the measurement's age, or
  the last command (:meth:`~.arm_motion.ArmMotion.since_measurement`);
* the rate box's fraction ``c`` and half-widths ``w``
  (:meth:`~.arm_motion.ArmMotion.rate_fraction`,
  :meth:`~.arm_motion.ArmMotion.executable_box`), and the change the last
  command made, which the lag margin counts (:meth:`~.arm_motion.ArmMotion.lag_of`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..methods.api import TickInput
from .arm_motion import ArmMotion
from .command import CommandPlan, ValidityProfile


#: s: ramps in shorter than this are steps (knot times are sent in nanoseconds).
RAMP_RESOLUTION = 1e-6


class ArmTrack:
    """The commanded motion of one filter (see the module docstring)."""

    def __init__(self, motion: ArmMotion, horizon: float) -> None:
        c = motion.config
        self.motion, self.config, self.horizon = motion, c, horizon
        n = motion.robot.n
        self.u_last = np.zeros(n)
        # The trajectory route's commands (record with t): the state at the
        # next command's start is predicted from them.
        self.plan = CommandPlan(ValidityProfile(c.command_validity, c.dt)) \
            if c.command_validity > 0 else None
        full = motion.limits.acceleration * c.dt
        self.v_ref = np.zeros(n)  # the velocity the tick's rate box is centred on
        self.rate = 1.0  # the tick's rate box, as a fraction of a·dt
        self.widths = full  # its half-widths (rad/s)
        self.w_prev = full  # the last command's change from the one before
        self.delta = np.zeros(n)  # the same change, signed (the jerk box's centre)
        self.sent = np.zeros(n)  # the command recorded last (record)

    @property
    def planned(self) -> bool:
        """Commands go out as trajectories that join the plan, the plan has
        them, and the arm has acceleration limits: the rate box is then
        centred on the plan's velocity."""
        return self.plan is not None and len(self.plan) > 0 and self.motion.limits.limited

    def method_tick(self, tick: TickInput) -> TickInput:
        """The tick as the method sees it: with jerk limits its box narrowed to
        :meth:`~.arm_motion.ArmMotion.jerk_box` around the last command and
        its change ``δ`` (the fallbacks and the deadline answer keep
        ``tick``'s whole box); else ``tick``."""
        if not self.motion.limits.has_jerk:
            return tick
        lo, hi = self.motion.jerk_box(tick.lo, tick.hi, self.u_last, self.delta)
        return dataclasses.replace(tick, lo=lo, hi=hi)

    def begin(self, t: float, v_arm: np.ndarray | None, q_age: float) -> None:
        """A tick at ``t`` starts: its centre ``v₀``; the rate box whole until
        :meth:`narrow` (the segment ``S`` bounds the whole box)."""
        if self.planned:
            assert self.plan is not None
            self.v_ref = self.plan.velocity(t + self.config.start_delay)
        else:
            self.v_ref = self.motion.since_measurement(v_arm, self.u_last, q_age)[0]
        self.rate = 1.0

    def narrow(self, gain: float, clearance: float) -> None:
        """The tick's rate box for the nearest pair ``clearance`` (m) beyond
        the margin (:meth:`~.arm_motion.ArmMotion.rate_fraction`)."""
        full = self.motion.limits.acceleration * self.config.dt
        fin = np.isfinite(full)
        c_prev = float(np.max(self.w_prev[fin] / full[fin], initial=0.0))
        self.rate = self.motion.rate_fraction(gain, clearance, c_prev)

    def end(self, u: np.ndarray) -> None:
        """The tick answered ``u``. The change the lag counts next is the one
        from the command before (:meth:`record` sets it again from what was
        sent, so a replay of the sent commands repeats it whatever ran)."""
        self.w_prev = self.motion.change(u, self.u_last)
        self.delta = u - self.u_last
        self.u_last = u

    def record(self, u: np.ndarray, t: float | None, hold: float, repeat: bool = False) -> None:
        """The command actually sent (:meth:`~.safety_filter.SafetyFilter.record_command`);
        ``hold``: its trajectory's hold (s), the longest ramp in; ``repeat``:
        the caller seeds the command sent before (a replay's ``u_prev``)."""
        self.u_last = np.asarray(u, dtype=float).copy()
        planned = self.plan is not None and t is not None and math.isfinite(t)
        # What was sent counts, its change from the one before (0 when equal),
        # never the change of what the tick computed: a late tick's command
        # (computed against the clock) is not what a replay computes. Only a
        # repeat of the command sent before changes nothing.
        if planned or not repeat or not np.array_equal(self.u_last, self.sent):
            self.w_prev = self.motion.change(self.u_last, self.sent)
            self.delta = self.u_last - self.sent
            self.sent = self.u_last
        if not planned:
            return
        assert self.plan is not None and t is not None  # (planned)
        start, lim = t + self.config.start_delay, self.motion.limits
        tau = lim.braking_time(self.u_last) if lim.limited else 0.0
        # with limits the trajectory ramps in from the plan's velocity at its
        # start: the velocity the controller is given stays continuous
        v0 = self.plan.velocity(start) if lim.limited and len(self.plan) else None
        ramp = min(lim.braking_time(self.u_last - v0), hold) if v0 is not None else 0.0
        # (knot times travel in whole nanoseconds: a ramp shorter than a
        # microsecond is a step, one that ends within one of the hold ends there)
        ramp = 0.0 if ramp < RAMP_RESOLUTION else \
            (hold if ramp > hold - RAMP_RESOLUTION else ramp)
        self.plan.push(start, self.u_last, tau, ramp, v0)

    def predict(self, q: np.ndarray, t: float, q_age: float,
                v_arm: np.ndarray | None = None) -> np.ndarray:
        """:meth:`~.safety_filter.SafetyFilter.predict`."""
        q = np.asarray(q, dtype=float)
        if not self.config.predict_state or not math.isfinite(q_age):
            return q
        if self.plan is not None and len(self.plan):
            return self.plan.predict(q, t - max(q_age, 0.0), t + self.config.start_delay)
        if q_age > 0:
            c_valid = self.config.command_validity > 0  # commands stop by their validity
            age = min(q_age, self.horizon if c_valid else 0.5)
            lag = self.motion.since_measurement(v_arm, self.u_last, age)[1]
            return q + self.u_last * age if lag is None else q + lag
        return q
