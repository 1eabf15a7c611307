"""What an arm with acceleration limits executes, as the filter's tick uses it.

:class:`ArmMotion` holds the filter's :class:`~..robot.limits.AccelerationLimits`
(from ``FilterConfig.acceleration``, ``jerk``) and the controller's
sample-and-hold period ``P_c`` (``controller_rate_hz``), and answers, per tick:

* the executable box: the velocity box and position-limit barriers, within
  the braking speed toward each position limit and within ``a·dt`` of the
  velocity the arm executes (:meth:`ArmMotion.executable_box`);
* the segment every command of that box is verified over,
  ``S = verified_travel(max(|lo|, |hi|), T, limits, P_c)``
  (:meth:`ArmMotion.tick_travel`, :func:`~.command.verified_travel`);
* how far a lagging arm can be from that segment, and the rate box's width
  that keeps it within a share of the clearance (:meth:`ArmMotion.rate_fraction`);
* the fallback, one period of the synchronised stop (:meth:`ArmMotion.brake`);
* the trajectory a command is sent as (:meth:`ArmMotion.profile`).

Without limits and with ``controller_rate_hz = 0`` (:attr:`ArmMotion.accounts_stop`
False) none of this changes a tick: the instant-velocity model of the paper.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from .command import ValidityProfile, verified_travel
from ..robot.limits import AccelerationLimits, lagged_travel, lagged_velocity

if TYPE_CHECKING:
    from ..methods.config import FilterConfig
    from ..distance.model import DistanceModel
    from ..methods.api import MethodOutput
    from ..robot.model import Robot


def config_limits(config: FilterConfig, robot: Robot) -> AccelerationLimits:
    """:class:`~..robot.limits.AccelerationLimits` from ``config.acceleration`` and
    ``config.jerk``: empty = none; one value for every joint, or one per joint
    in the robot's order.

    Raises:
        ValueError: naming the field, on a count that is neither 1 nor ``n``.
    """
    n = robot.n
    if not config.acceleration:
        return AccelerationLimits.none(n)
    vals = {}
    for name in ("acceleration", "jerk"):
        v = tuple(getattr(config, name)) or (math.inf,)
        if len(v) not in (1, n):
            raise ValueError(f"{name}: need 1 value or {n} (one per joint: "
                             f"{', '.join(robot.joint_names)}), got {len(v)}")
        vals[name] = np.full(n, float(v[0])) if len(v) == 1 else np.array(v, dtype=float)
    return AccelerationLimits(vals["acceleration"], vals["jerk"], "parameter")


def executed_velocity(v_arm: np.ndarray | None, last_command: np.ndarray) -> np.ndarray:
    """The velocity the arm executes, the rate box's centre: ``v_arm`` (a
    measurement) when it has ``n`` finite values, else the last command sent."""
    if v_arm is not None:
        v = np.asarray(v_arm, dtype=float).reshape(-1)
        if v.shape == last_command.shape and np.all(np.isfinite(v)):
            return v
    return last_command


class ArmMotion:
    """The acceleration limits and controller period of one filter configuration."""

    #: A command may leave the rate box by this much (rad/s, a solver's
    #: tolerance) and is then clipped into it; farther out it is refused.
    rate_tolerance = 1e-6

    def __init__(self, robot: Robot, config: FilterConfig) -> None:
        self.robot, self.config = robot, config
        self.limits = config_limits(config, robot)
        self.period = config.controller_period  # P_c (s)

    @property
    def accounts_stop(self) -> bool:
        """Whether commands are verified with their stop (acceleration limits)
        or a controller's hold (``controller_rate_hz``): False = the
        instant-velocity model, every tick as before limits existed."""
        return self.limits.limited or self.period > 0

    def since_measurement(self, v_arm: np.ndarray | None, last: np.ndarray, age: float
                          ) -> tuple[np.ndarray, np.ndarray | None]:
        """``(v, Δq)``: the velocity the arm executes when the command starts,
        and its displacement since the measurement, for a velocity ``v_arm``
        measured ``age`` s ago while the arm was commanded ``last``: the
        plant moves from ``v_arm`` toward ``last`` at the limits
        (:func:`~..robot.limits.lagged_velocity`, :func:`~..robot.limits.lagged_travel`).
        Without limits, a valid measurement or an age: ``(v_arm or last, None)``."""
        v = executed_velocity(v_arm, last)
        if v is last or not self.limits.limited or not (math.isfinite(age) and age > 0):
            return v, None
        a = self.limits.acceleration
        return lagged_velocity(v, last, a, age), lagged_travel(v, last, a, age)

    def lag_gain(self, distance: DistanceModel) -> float:
        """``Λ = max_p Σ_j ρ_pj·a_j`` (m/s²): how fast a pair's distance can
        change under the joints' accelerations (the Lipschitz bound; joints
        without a limit change at once and count 0). 0 without limits."""
        a = self.limits.acceleration
        if not self.limits.limited or not distance.pairs:
            return 0.0
        a = np.where(np.isfinite(a), a, 0.0)
        return float(distance.motion_bound(a, np.arange(len(distance.pairs))).max())

    def lag(self, gain: float, c: float, c_prev: float = 1.0) -> float:
        """The lag (m) of a uniform rate box of fraction ``c`` (the previous
        change ``c_prev``), by the bound ``Λ`` (``gain``, :meth:`lag_gain`):
        ``Λ·dt·(c²·dt/2 + (c + c_prev)·P_c)``; :meth:`lag_of` is the exact
        per-joint form."""
        dt, P = self.config.dt, self.period
        return gain * dt * (0.5 * c * c * dt + (c + c_prev) * P)

    def lag_of(self, distance: DistanceModel, w: np.ndarray, w_prev: np.ndarray) -> float:
        """How far (m) a lagging arm can be from the verified segment when the
        command differs from the velocity it starts from by at most ``w_j``
        (rad/s, the rate box's half-widths) and the previous one did by
        ``w_prev_j``.

        A change ``w_j`` leaves joint ``j`` behind ``q + u·s`` by
        ``w_j²/(2a_j)`` while it accelerates (the plan's own ramp in, or the
        arm's lag), plus ``w_j·P_c`` while a sample-and-hold controller has
        not picked the command up; so does the previous change, whose pick-up
        may come after the measurement the tick predicts from. Every pair's
        distance moves by at most ``Σ_j ρ_pj·(w_j²/(2a_j) + (w_j +
        w_prev_j)·P_c)`` (the Lipschitz bound); 0 without limits. Joints
        without a limit change at once and count 0."""
        a = self.limits.acceleration
        if not self.limits.limited or not distance.pairs:
            return 0.0
        fin = np.isfinite(a)
        w, w_prev = np.where(fin, w, 0.0), np.where(fin, w_prev, 0.0)
        dev = 0.5 * w * w / np.where(fin, a, 1.0) + (w + w_prev) * self.period
        return float(distance.motion_bound(dev, np.arange(len(distance.pairs))).max())

    def rate_fraction(self, gain: float, clearance: float, c_prev: float = 1.0) -> float:
        """The rate box's fraction ``c`` of ``a·dt`` for a tick whose nearest
        pair is ``clearance`` (m) beyond the margin.

        The bend toward a new command may use ``lag_fraction × clearance``:
        ``c`` solves ``lag(c) = lag_fraction·clearance`` (:meth:`lag`) within
        ``[min_rate_fraction, 1]``. Far from obstacles the whole box (``c =
        1``); near them the command turns more slowly, and the lag margin the
        tick keeps (:meth:`lag_of`) stays small. ``lag_fraction = 0``:
        always ``c = 1``.
        """
        cfg = self.config
        full = self.lag(gain, 1.0, c_prev)
        if full <= 0.0 or cfg.lag_fraction <= 0.0:
            return 1.0
        if clearance < 0.0:
            # Inside the margin the construction needs its whole ball to find
            # the clear side (a narrow box's ball may hold no clear sample).
            return 1.0
        budget = cfg.lag_fraction * clearance
        if budget >= full:
            return 1.0
        # lag(c) = A·c² + B·c + B·c_prev with A = Λ·dt²/2, B = Λ·dt·P_c
        A, B = 0.5 * gain * cfg.dt ** 2, gain * cfg.dt * self.period
        rest = budget - B * c_prev
        c = 2.0 * rest / (B + math.sqrt(B * B + 4.0 * A * rest)) if rest > 0 else 0.0
        return min(max(c, cfg.min_rate_fraction), 1.0)

    def change(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``|u − v|`` within ``a·dt`` per joint: a command's change from the
        velocity it started from (:meth:`lag_of`'s ``w_prev``)."""
        return np.minimum(np.abs(u - v), self.limits.acceleration * self.config.dt)

    def executable_box(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, lower: np.ndarray,
                       upper: np.ndarray, v: np.ndarray, horizon: float, rate: float = 1.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lo, hi, w)``: ``[lo, hi]`` within what the arm can execute, and
        the rate box's half-widths ``w``:

        * toward a position limit ``δ_j`` away, ``|u_j| ≤ √((a_j·H)² +
          2·a_j·δ_j) − a_j·H`` with ``H = T + P_c`` (the command is held that
          long before it brakes; :meth:`~..robot.limits.AccelerationLimits.limit_speed`);
        * within ``w_j`` of the executed velocity ``v``: ``rate·a_j·dt``
          (``rate`` from :meth:`rate_fraction`), wider where the joint must
          brake for its position limit, up to ``a_j·dt``. The rate box wins
          where the two disagree (an arm cannot brake harder than ``a``): the
          bounds are clipped into it, so ``lo ≤ hi`` always.

        Args:
            q: the tick's joint positions; ``lower``, ``upper`` the limits
                (less the margin); ``v`` the executed velocity; ``horizon`` T.
        """
        lim = self.limits
        H = horizon + self.period
        top, bottom = lim.limit_speed(upper - q, H), -lim.limit_speed(q - lower, H)
        full = lim.acceleration * self.config.dt
        w = np.minimum(np.maximum.reduce([rate * full, v - top, bottom - v]), full)
        hi, lo = np.minimum(hi, top), np.maximum(lo, bottom)
        return np.clip(lo, v - w, v + w), np.clip(hi, v - w, v + w), w

    def jerk_box(self, lo: np.ndarray, hi: np.ndarray, u_last: np.ndarray,
                 delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The part of ``[lo, hi]`` whose commands change by at most ``j·dt²``
        per joint from the last change ``δ = u_last − u_before`` (commanded
        jerk ``|u − 2·u_last + u_before|/dt² ≤ j``); where none does, the
        point of ``[lo, hi]`` nearest to it (``lo ≤ hi`` stays true).

        Only the method's box: the braking the guarantee relies on (the
        fallback, the deadline answer, the recovery step, a dead filter's
        trajectory) keeps the whole rate box, so a jerk limit never costs
        the stop the proof assumes.
        """
        J = self.limits.jerk * self.config.dt ** 2  # (inf where not limited: the whole box)
        centre = u_last + delta
        return np.clip(centre - J, lo, hi), np.clip(centre + J, lo, hi)

    def tick_travel(self, lo: np.ndarray, hi: np.ndarray, T: float) -> tuple[float, float]:
        """``(S, duration)`` (s) for the tick's whole box ``[lo, hi]``:
        ``S = verified_travel(max(|lo|, |hi|), T, limits, P_c)`` (``τ`` grows
        with ``|u_j|``: the corner bounds every command in the box), and how
        long such a command acts, ``T + τ + P_c`` (moving obstacles are
        placed where they are then)."""
        corner = np.maximum(np.abs(lo), np.abs(hi))
        tau = self.limits.braking_time(corner) if self.limits.limited else 0.0
        return verified_travel(corner, T, self.limits, self.period), T + tau + self.period

    def brake(self, v: np.ndarray, vmax: np.ndarray) -> np.ndarray:
        """One period of the synchronised stop from ``v``,
        ``limits.brake_step(v, dt)`` within ``±vmax``: every joint within
        ``a_j·dt`` of ``v``, the direction kept (zero without limits)."""
        return np.clip(self.limits.brake_step(v, self.config.dt), -vmax, vmax)

    def executable(self, out: MethodOutput, v: np.ndarray, w: np.ndarray) -> MethodOutput:
        """``out`` with its command clipped into the rate box ``v ± w`` when
        it is outside by at most :attr:`rate_tolerance` (solver round-off), or
        refused (``u = None``: the tick brakes) beyond."""
        assert out.u is not None
        lo, hi = v - w, v + w
        excess = float(np.max(np.maximum(lo - out.u, out.u - hi)))
        if excess <= 0.0:
            return out
        if excess > self.rate_tolerance:
            return dataclasses.replace(out, u=None, reason=f"{out.path}: command beyond the "
                                       f"acceleration limits by {excess:.3g} rad/s in a period")
        return dataclasses.replace(out, u=np.clip(out.u, lo, hi))

    @staticmethod
    def velocity_expiry(horizon: float) -> float:
        """The velocity route's expiry: ``T`` after the command's start, for
        any ``u``. Until then the arm runs at ``u``; from it
        ``command_watchdog`` brakes with
        :meth:`~..robot.limits.AccelerationLimits.brake_step` at its own period
        ``dt_w`` (zero at once without limits): stepped braking from the
        expiry on travels ``u·(τ/2 − dt_w/2)``, and a controller's hold of
        each step at most ``u·P_c`` more, so the whole travel stays within
        :func:`~.command.verified_travel`, the segment the tick verified."""
        return float(horizon)

    def profile(self, u: np.ndarray, horizon: float) -> ValidityProfile:
        """The trajectory for command ``u`` held for ``horizon = T``: to rest
        over ``max(period, τ)``, ``τ = limits.braking_time(u)`` (each joint
        decelerates by ``|u_j|/ramp ≤ a_j``). Its whole travel ``u·(T + τ/2)``
        plus a controller's hold ``u·P_c`` is :func:`~.command.verified_travel`,
        the segment the tick verified (for ``T`` up to the tick's horizon).
        Exactly ``ValidityProfile(T, period)`` without limits."""
        tau = self.limits.braking_time(u) if self.limits.limited else 0.0
        dt = self.config.dt
        return ValidityProfile(horizon, dt, tau) if tau else ValidityProfile(horizon, dt)
