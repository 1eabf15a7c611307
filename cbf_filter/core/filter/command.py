"""How long a filtered command may act, and the motion that enforces it.

A velocity command ``u`` is proven safe for a horizon ``T``: the filter checks
the straight step ``q → q + u·s`` for ``s ∈ [0, S]``. A driver executes a
command until the next one arrives, so the proof must cover what really
happens: every command travels at most ``u·S``, whatever comes after it,
with ``S`` from one formula, :func:`verified_travel`::

    S = T + τ/2 + P_c,    τ = max_j |u_j|/a_j,    P_c = 1/controller_rate_hz

``τ`` is the synchronised stop at the joints' acceleration limits ``a``
(:class:`~..robot.limits.AccelerationLimits`; 0 without limits), ``P_c`` the sample
and hold of a controller that reads the command once per period (0 for a
continuous one). Without limits and with a continuous controller, ``S = T``.

* As a trajectory (joint_trajectory_controller): ``u`` held, then a linear
  ramp to rest over ``max(period, τ)`` (:class:`ValidityProfile`, within the
  limits), timed so that its whole travel is ``u·(T + τ/2)``; a controller
  that samples it every ``P_c`` and holds the sample travels at most ``u·P_c``
  more. The controller holds the last point at rest when no newer trajectory
  arrives.
* As a velocity array (forward command controllers): the absolute expiry
  ``t + T`` travels in the message (:meth:`~.safety_filter.SafetyFilter.velocity_expiry`);
  from it ``command_watchdog`` brakes with
  :meth:`~..robot.limits.AccelerationLimits.brake_step` at its own rate (zero at once
  without limits): ``u·T`` at full speed, ``≤ u·τ/2`` braking in steps from
  their start, and ``≤ u·P_c`` for the controller's hold of each step.

Along either route the joints move by ``u·φ(t)`` with ``0 ≤ φ(t) ≤ S``:
every point reached lies on the verified step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot.limits import AccelerationLimits


def verified_travel(u: np.ndarray, horizon: float, limits: AccelerationLimits | None = None,
                    controller_period: float = 0.0) -> float:
    """``S = T + τ/2 + P_c`` (s): how far along ``u`` a command moves the arm
    when no other follows it, as the factor of ``u`` (the displacement is at
    most ``u·S``). The one formula the tick's verification, the profile, the
    routes and the tests use.

    Args:
        u: the command (rad/s), or the corner ``max(|lo|, |hi|)`` of a box of
            commands (``τ`` only grows with ``|u_j|``: the box's ``S`` covers
            every command in it).
        horizon: ``T`` (s), how long ``u`` is held at full speed.
        limits: the joints' acceleration limits (None: none, ``τ = 0``).
        controller_period: ``P_c`` (s), the period at which the controller
            samples the command and holds it (0: continuous).
    Returns:
        ``T + τ/2 + P_c`` with ``τ = max_j |u_j|/a_j``; exactly ``T`` without
        limits and with ``P_c = 0``.
    """
    travel = float(horizon) if limits is None else limits.stop_travel(u, horizon)
    return travel + float(controller_period) if controller_period else travel


@dataclass(frozen=True)
class ValidityProfile:
    """Velocity ``u`` for ``hold``, then linearly to zero over ``ramp =
    max(period, braking)``: the continuous travel ``φ(validity) = T + τ/2``
    (``τ = braking``), with ``hold = T + τ/2 − ramp/2``.

    ``braking = τ`` is the command's synchronised stop at the acceleration
    limits (:meth:`~..robot.limits.AccelerationLimits.braking_time`; 0 without
    limits: then ``ramp = period``, ``hold = T − period/2`` and the travel is
    ``T``, as before limits existed). The ramp decelerates joint ``j`` by
    ``|u_j|/ramp ≤ a_j``. A controller that samples the profile every ``P_c``
    and holds each sample travels at most ``u·P_c`` more
    (:func:`verified_travel`).

    With ticks on time the next command arrives within the hold when
    ``T ≥ 1.5 × period`` (the arm moves at ``u``, as the filter modelled); a
    late tick costs speed, and a missing one stops the arm at ``validity``.
    """

    horizon: float  # T (s): the command's full-speed horizon
    period: float  # the tick period (s): the shortest ramp
    braking: float = 0.0  # τ (s): the command's stop at the acceleration limits

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon) and math.isfinite(self.period)
                and 0 < self.period <= self.horizon):
            raise ValueError(f"validity profile: need 0 < period <= horizon, got period "
                             f"{self.period!r}, horizon {self.horizon!r}")
        if not (math.isfinite(self.braking) and self.braking >= 0):
            raise ValueError(f"validity profile: braking must be finite and >= 0, got "
                             f"{self.braking!r}")

    @property
    def ramp(self) -> float:
        return max(self.period, self.braking)

    @property
    def total(self) -> float:
        """``T + τ/2`` (s): the whole continuous travel, as the factor of ``u``."""
        return self.horizon + 0.5 * self.braking

    @property
    def hold(self) -> float:
        return self.total - 0.5 * self.ramp

    @property
    def validity(self) -> float:
        """When the trajectory is at rest (s from the command's start)."""
        return self.total + 0.5 * self.ramp

    def times(self) -> np.ndarray:
        """Knot times (s from the command's start): start, end of hold, rest."""
        return np.array([0.0, self.hold, self.validity])

    def speed(self, t: np.ndarray | float) -> np.ndarray:
        """The velocity factor ``φ'(t)`` in ``[0, 1]``."""
        t = np.asarray(t, dtype=float)
        return np.clip((self.validity - t) / self.ramp, 0.0, 1.0) * (t >= 0.0)

    def travel(self, t: np.ndarray | float) -> np.ndarray:
        """``φ(t) = ∫₀ᵗ φ'`` (s): the displacement is ``u·φ(t)``; ``φ ≤ T + τ/2``."""
        return _ramp_travel(np.asarray(t, dtype=float), self.hold, self.ramp, self.validity)

    def knots(self, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The profile as trajectory points from state ``q``.

        Returns:
            ``(times (3,), positions (3, n), velocities (3, n))``: cubic Hermite
            interpolation of these knots reproduces the profile exactly (each
            segment is a polynomial of degree ≤ 2 in ``t``).
        """
        t = self.times()
        phi = self.travel(t)
        s = self.speed(t)
        return t, q[None, :] + phi[:, None] * u[None, :], s[:, None] * u[None, :]


def _ramp_in_travel(t: np.ndarray, ramp_in: np.ndarray) -> np.ndarray:
    """``ψ(t) = ∫₀ᵗ (1 − s/t_r)⁺ ds``: ``t − t²/(2t_r)`` up to ``t_r``, then
    ``t_r/2`` (per row; ``t_r = 0``: 0)."""
    t = np.clip(t, 0.0, ramp_in)
    return t - 0.5 * t * t / np.where(ramp_in > 0, ramp_in, 1.0)


def ramp_knots(times: np.ndarray, P: np.ndarray, V: np.ndarray, v0: np.ndarray, u: np.ndarray,
               ramp_in: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knots of a profile (:meth:`ValidityProfile.knots` for ``u``) that ramps
    in from ``v0`` over ``ramp_in`` s (``ramp_in`` at most the hold): a knot at
    ``t_r`` at velocity ``u``, the first at ``v0``, and every position from
    ``t_r`` on shifted by ``(v₀ − u)·t_r/2``. Cubic Hermite interpolation
    reproduces the ramp exactly (its velocity is linear in ``t``)."""
    shift = (v0 - u) * ramp_in
    P = P + np.where(times[:, None] >= ramp_in, 0.5 * shift[None, :],
                     (times - 0.5 * times ** 2 / ramp_in)[:, None] * (v0 - u)[None, :])
    V = V.copy()
    V[0] = v0
    k = int(np.searchsorted(times, ramp_in))
    if k < times.size and times[k] - ramp_in < 1e-6:  # the ramp ends at a knot
        return times, P, V
    p_r = P[0] + (0.5 * (v0 + u) * ramp_in)
    return (np.insert(times, k, ramp_in), np.insert(P, k, p_r, axis=0),
            np.insert(V, k, u, axis=0))


def _ramp_travel(t: np.ndarray, hold, ramp, validity) -> np.ndarray:
    """``φ(t)`` of a hold-then-ramp profile (arrays broadcast: one profile per row)."""
    t = np.clip(t, 0.0, validity)
    late = np.maximum(t - hold, 0.0)
    return t - 0.5 * late ** 2 / ramp


class CommandPlan:
    """The trajectories the trajectory route sent, as velocity over time.

    Each command ``k`` of a tick at ``t_k`` is a trajectory stamped ``S_k =
    t_k + D``; the controller runs command ``k − 1`` until ``S_k`` and then
    ``k``'s profile, so the arm's velocity at any time is the plan's
    ``v(t) = u_j·φ'(t − S_j)`` for the newest ``S_j ≤ t``. The state at the
    next command's start is the measured state plus what the plan commanded
    since its stamp,

        q̂(S) = q(τ) + ∫_τ^S v(t) dt,

    exact for an arm that executes its trajectories (whatever their first
    points say), and with no feedback from one prediction to the next: an
    error (a late trajectory, a lagging drive) is not carried forward, the
    next measurement replaces it.
    """

    def __init__(self, profile: ValidityProfile, depth: int = 8) -> None:
        self.profile = profile
        self.depth = depth
        self.starts = np.zeros(0)  # (k,) s, on the filter's clock (step's t), increasing
        self.velocities = np.zeros((0, 0))  # (k, n) rad/s: the commands' u
        self.braking = np.zeros(0)  # (k,) s: each command's τ (its profile's ramp)
        self.ramp_from = np.zeros((0, 0))  # (k, n) rad/s: the velocity each one ramps in from
        self.ramp_in = np.zeros(0)  # (k,) s: how long that ramp takes (0: a step)

    def __len__(self) -> int:
        return self.starts.size

    def push(self, start: float, u: np.ndarray, braking: float = 0.0,
             ramp_in: float = 0.0, ramp_from: np.ndarray | None = None) -> None:
        """A command sent: from ``start`` on it is in force (the newest wins),
        along the plan's profile with ``braking = τ`` (its stop at the
        acceleration limits; 0 without). With ``ramp_in > 0`` it starts at
        the plan's velocity at ``start`` and reaches ``u`` linearly over
        ``ramp_in`` s (:meth:`ramp_knots`): the velocity the controller is
        given is then continuous from one command to the next (``ramp_from``:
        that velocity, when the caller already has it)."""
        u = np.array(u, dtype=float)[None, :]
        if ramp_in > 0 and len(self):
            v0 = (self.velocity(start) if ramp_from is None else
                  np.asarray(ramp_from, dtype=float))[None, :]
        else:
            v0 = u
        self.velocities = np.vstack([self.velocities, u])[-self.depth:] if len(self) else u
        self.starts = np.append(self.starts, float(start))[-self.depth:]
        self.ramp_from = np.vstack([self.ramp_from, v0])[-self.depth:] \
            if self.ramp_from.size else v0
        self.braking = np.append(self.braking, float(braking))[-self.depth:]
        self.ramp_in = np.append(self.ramp_in, float(ramp_in) if v0 is not u else 0.0
                                 )[-self.depth:]

    def _travel_fn(self):
        """``φ`` of each kept command's profile (its own ramp to rest)."""
        p = self.profile
        if not np.any(self.braking):
            return p.travel
        ramp = np.maximum(p.period, self.braking)
        total = p.horizon + 0.5 * self.braking
        hold, validity = total - 0.5 * ramp, total + 0.5 * ramp
        return lambda t: _ramp_travel(t, hold, ramp, validity)

    def travel(self, a: float, b: float) -> np.ndarray:
        """``∫_a^b v(t) dt`` (rad): each command over its part of ``[a, b]``,
        until the next one's start (nothing before the oldest kept), with its
        ramp in: ``u·φ(t) + (v₀ − u)·ψ(t)``, ``ψ(t) = t − t²/(2t_r)`` up to
        ``t_r``, then ``t_r/2``."""
        s, travel = self.starts, self._travel_fn()
        lo, hi = np.maximum(a, s), np.minimum(b, np.append(s[1:], math.inf))
        w = np.where(hi > lo, travel(hi - s) - travel(lo - s), 0.0)
        out = (w[:, None] * self.velocities).sum(axis=0)
        if np.any(self.ramp_in):
            psi = np.where(hi > lo, _ramp_in_travel(hi - s, self.ramp_in)
                           - _ramp_in_travel(lo - s, self.ramp_in), 0.0)
            out = out + (psi[:, None] * (self.ramp_from - self.velocities)).sum(axis=0)
        return out

    def velocity(self, t: float) -> np.ndarray:
        """The plan's velocity at ``t`` (rad/s): the newest command started by
        ``t``, on its profile; zero before the oldest kept."""
        k = int(np.searchsorted(self.starts, t, side="right")) - 1
        if k < 0:
            return np.zeros(self.velocities.shape[1]) if self.velocities.size else np.zeros(0)
        x = t - self.starts[k]
        p = self.profile  # (command k's own stop: its ramp to rest)
        speed = float(ValidityProfile(p.horizon, p.period, float(self.braking[k])).speed(x))
        v = self.velocities[k] * speed
        t_r = float(self.ramp_in[k])
        if t_r > 0 and x < t_r:
            v = v + (self.ramp_from[k] - self.velocities[k]) * (1.0 - x / t_r)
        return v

    def last_ramp(self) -> tuple[np.ndarray, float] | None:
        """``(v₀, t_r)`` of the newest command when it ramps in, else None."""
        if not len(self) or self.ramp_in[-1] <= 0:
            return None
        return self.ramp_from[-1].copy(), float(self.ramp_in[-1])

    def predict(self, q: np.ndarray, tau: float, at: float) -> np.ndarray:
        """``q̂(at) = q + ∫_τ^at v`` (see the class).

        Args:
            q: measured joint positions, stamped ``tau`` (s, the plan's clock).
            tau: the measurement's time.
            at: when the next command starts.
        Returns:
            the predicted positions (n,); ``q`` when the plan is empty.
        """
        q = np.asarray(q, dtype=float)
        if not len(self) or at <= tau:
            return q
        return q + self.travel(tau, at)


def command_start(tick_start: float, published: float, start_delay: float) -> float:
    """When a command's profile starts: ``min(published, tick_start + D)``.

    Anchoring at the tick's start would hand the arm only the tail of the
    profile of a tick that computed long (under load the arm then barely
    moves, and cannot get out of the way of a moving obstacle); anchoring at
    publication alone would let a very late command act past what its tick
    verified moving obstacles for. With ``D = FilterConfig.start_delay``
    the command acts within ``[tick_start, tick_start + D + validity]``.

    Args:
        tick_start, published: the tick's start and the command's
            publication, on one clock (any unit: s, or int ns).
        start_delay: D, in the same unit.
    """
    return min(published, tick_start + start_delay)


def hermite_sample(times: np.ndarray, positions: np.ndarray | None, velocities: np.ndarray,
                   t: float) -> tuple[np.ndarray | None, np.ndarray]:
    """Sample a trajectory the way a trajectory controller interpolates it.

    Args:
        times: knot times (K,), increasing, relative to the trajectory start.
        positions: (K, n) or None (velocity-only points: linear in velocity).
        velocities: (K, n).
        t: time since the start (s).

    Returns:
        ``(position or None, velocity)`` at ``t``. Before the first knot: the
        first point; after the last: the last position at rest (zero
        velocity), as joint_trajectory_controller holds the last point.
    """
    times = np.asarray(times, dtype=float)
    V = np.asarray(velocities, dtype=float)
    P = None if positions is None else np.asarray(positions, dtype=float)
    if t >= times[-1]:
        return (None if P is None else P[-1].copy()), np.zeros(V.shape[1])
    if t <= times[0]:
        return (None if P is None else P[0].copy()), V[0].copy()
    k = int(np.searchsorted(times, t, side="right")) - 1
    h = times[k + 1] - times[k]
    s = (t - times[k]) / h
    if P is None:
        return None, (1 - s) * V[k] + s * V[k + 1]
    # Cubic Hermite basis and its derivative (in s; velocities scaled by h).
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    p = h00 * P[k] + h10 * h * V[k] + h01 * P[k + 1] + h11 * h * V[k + 1]
    v = (d00 * P[k] + d10 * h * V[k] + d01 * P[k + 1] + d11 * h * V[k + 1]) / h
    return p, v
