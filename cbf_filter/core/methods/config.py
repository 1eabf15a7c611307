"""``FilterConfig``: the filter's parameters, with units, and what each accepts.

One declaration per fact: the node's parameter list (``nodes/filter_params.py``)
takes its ranges and choices from :data:`FILTER_CHECKS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .checks import Check, Choice, Number, first_violation
from .risk import sample_count

@dataclass
class FilterConfig:
    """Filter parameters; units in the comments. :meth:`validate` names the
    first bad field."""

    method: str = "sampled_cbf"  # sampled_cbf | linearized_sdf | passthrough
    rate_hz: float = 100.0  # tick rate (Hz); dt = 1/rate_hz
    risk: float = 0.2  # target violation probability ε → N by Lemma 3
    beta: float = 0.05  # confidence parameter β
    risk_dim: int = 50  # e in the a-priori sample count (paper: n²+1)
    samples: int = 0  # N; 0 = from risk
    kappa: float = 100.0  # CBF gain (1/s); γ = min(1, κ·dt)
    margin: float = 0.003  # safe set h ≥ margin (m)
    velocity_scale: float = 1.0  # fraction of the URDF velocity limits
    latency_factor: float = 1.0  # reachable ball uses dt·latency_factor
    # s a command may act (enforced downstream); the horizon is max(dt·latency_factor, this)
    command_validity: float = 0.0
    # fraction of the period a tick may compute; past it, the deadline command (0 = no deadline)
    tick_budget: float = 0.0
    joint_limit_gain: float = 50.0  # κ_q of the position-limit barriers (1/s)
    joint_limit_margin: float = 0.01  # rad kept from position limits
    seed: int = 0  # sampler seed
    fallback: str = "zero"  # zero | recover (linearised-SDF step away, else zero)
    moving_fallback: str = "recover"  # the fallback when the scene has moving obstacles
    moving_clearance_time: float = 0.3  # s: keep a moving obstacle's travel over this time too
    recovery_gain: float = 100.0  # 1/s: the step away asks ḋ ≥ gain·(margin − d) (capped at 1/dt)
    min_ball_scale: float = 0.1  # sampled_cbf: smallest input-set scale s (1 = the paper's fixed ball)
    ball_headroom: float = 1.25  # s = clip(headroom · max_j |u_nom_j|/v_j, min_ball_scale, 1)
    step_per_clearance: float = 0.0  # sampled_cbf: body motion per tick ≤ this·h + min_step (0 = off)
    min_step: float = 0.001  # m
    predict_state: bool = True  # advance q by the last command over the measurement's age
    structure: str = "aligned"  # full | diagonal | aligned
    basis: str = "contacts"  # aligned: V from the closest pairs' normals (contacts) or the samples
    # sampled_cbf: maximise b along the nominal's free step, at the clear sample nearest it
    # (clear_sample), or d = b(q) (state, the paper)
    objective: str = "nominal"
    barrier_form: str = "exact"  # exact (SOCP, Clarabel) | linear (OSQP)
    h_scale: float = 0.0  # ℓ (m); 0 = automatic
    solver_tolerance: float = 1e-8
    cbf_rows: bool = False  # impose (16c) at the samples
    verify_rounds: int = 3  # sampled_cbf: rebuilds with the step's failing point added as a sample
    verify_fraction: float = 0.9  # sampled_cbf: end point accepted when h ≥ this · margin
    activation_distance: float = 0.1  # linearized_sdf: pairs closer than this (m)
    # rad/s² per joint in the robot's order (one value: every joint); () = none, inf = that joint
    acceleration: tuple[float, ...] = ()
    jerk: tuple[float, ...] = ()  # rad/s³ per joint (reported; () = none given)
    # Hz at which the downstream controller samples the command and holds it (0 = continuous)
    controller_rate_hz: float = 0.0
    # with acceleration limits: the share of the clearance beyond the margin that a command's
    # bend toward a new velocity may use (the rate box narrows near obstacles; 0 = the whole a·dt)
    lag_fraction: float = 0.25
    # the narrowest rate box, as a fraction of a·dt (the command can always change this much)
    min_rate_fraction: float = 0.1
    # sampled_cbf: a constructed tick first tries the previous barrier with only d refitted to
    # its samples, and keeps it when it passes the nominal unchanged (False: always build)
    reuse_barrier: bool = True
    # sampled_cbf, m/s²: 0 = the paper's linear rate b(q + uS) ≥ (1 − κS)·b(q); > 0 = the
    # braking-distance rate ḃ ≥ −√(2·a_h·b) with this a_h (measured against it: method.md)
    barrier_deceleration: float = 0.0

    def validate(self) -> "FilterConfig":
        """``self`` if every field passes :data:`FILTER_CHECKS` (and
        ``command_validity`` is 0 or at least one period), else ValueError
        naming the first bad field."""
        err = first_violation(self, FILTER_CHECKS)
        if err is not None:
            raise err
        if self.command_validity and self.command_validity < self.dt:
            raise ValueError(f"command_validity: must be 0 or in [1/rate_hz = {self.dt:g}, 1] s, "
                             f"got {self.command_validity!r}")
        for name in ("acceleration", "jerk"):
            _check_limits(name, getattr(self, name))
        if self.jerk and not self.acceleration:
            raise ValueError("jerk: needs acceleration limits too (acceleration is empty)")
        return self

    @property
    def controller_period(self) -> float:
        """``P_c`` (s): the controller's sample-and-hold period, 0 = continuous."""
        return 1.0 / self.controller_rate_hz if self.controller_rate_hz > 0 else 0.0

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def budget(self) -> float:
        """s a tick may compute (``tick_budget`` of the period; ``inf``: no deadline)."""
        return self.tick_budget * self.dt if self.tick_budget > 0 else math.inf

    @property
    def gamma(self) -> float:
        """``γ = min(1, κ·dt)``: the CBF rate per tick (a larger κ·dt would ask
        for more than the whole barrier value in one step)."""
        return cbf_gamma(self.kappa, self.dt)

    @property
    def horizon(self) -> float:
        """T (s): how long a command is proven for, ``max(dt·latency_factor,
        command_validity)``; the routes downstream stop it by ``command_validity``."""
        return max(self.dt * self.latency_factor, self.command_validity)

    @property
    def start_delay(self) -> float:
        """D (s): a command starts acting ``D`` after its tick started (the
        trajectory route: exactly then; the velocity route: at its
        publication, at most ``D`` late, :func:`~..filter.command.command_start`), so
        it acts within ``[t, t + D + T + dt/2]`` and what moves is kept clear
        until then. Two periods: a tick that computes up to a period and a
        half (a constructed tick on a loaded machine) still reaches the
        controller before its start. 0 without a validity (simulation: each
        command acts for one period from its tick)."""
        return START_DELAY_PERIODS * self.dt if self.command_validity > 0 else 0.0

    def sample_count(self) -> int:
        return self.samples or sample_count(self.risk, self.beta, self.risk_dim)


def cbf_gamma(kappa: float, horizon: float) -> float:
    """``γ = min(1, κ·T)`` of the barrier condition ``b(q + uT) ≥ (1 − γ) b(q)``
    for a step held ``T`` (s)."""
    return min(1.0, kappa * horizon)


def barrier_gamma(kappa: float, deceleration: float, horizon: float, b_q: float) -> float:
    """``γ`` of the QP's row ``b(q + u·S) ≥ (1 − γ)·b(q)`` for a segment
    ``S = horizon`` (s) and the barrier's value ``b_q = b(q)`` (m).

    The paper's linear rate: ``γ = min(1, κ·S)``. With a deceleration ``a_h =
    deceleration > 0`` (``barrier_deceleration``), the braking-distance rate
    ``ḃ ≥ −√(2·a_h·b)`` over the segment instead: ``γ = min(1, S·√(2·a_h/b_q))``
    (the clearance may fall only as fast as braking at ``a_h`` could still stop
    it at the boundary).
    """
    if deceleration <= 0.0:
        return cbf_gamma(kappa, horizon)
    if b_q <= 0.0:
        return 1.0
    return min(1.0, horizon * math.sqrt(2.0 * deceleration / b_q))


def _check_limits(name: str, values: object) -> None:
    """``values`` is a tuple (or list) of numbers > 0 (``inf`` allowed), else
    ValueError naming the field. The count (1 or one per joint) is checked
    against the robot by the filter."""
    ok = isinstance(values, (tuple, list)) and all(
        not isinstance(v, bool) and isinstance(v, (int, float)) and not math.isnan(v) and v > 0
        for v in values)
    if not ok:
        raise ValueError(f"{name}: must be a list of numbers > 0 per joint (inf = not limited, "
                         f"empty = none), got {values!r}")


#: The values of the ``method`` parameter, in the order the choices are
#: listed: the names of :data:`.registry.METHOD_CLASSES`, which refuses to
#: import when the two differ (a configuration is checked before any method
#: is built, so the names are here, below the methods that read the config).
METHODS: tuple[str, ...] = ("sampled_cbf", "linearized_sdf", "passthrough")

#: D = this many periods (:attr:`FilterConfig.start_delay`).
START_DELAY_PERIODS = 2

_POSITIVE = Number(lo=0.0, lo_open=True)
_NON_NEGATIVE = Number(lo=0.0)
_FRACTION = Number(lo=0.0, hi=1.0)
_FALLBACKS = Choice(("zero", "recover"))

#: What each field of :class:`FilterConfig` accepts, in the order they are
#: checked (``seed``, ``risk_dim``, ``predict_state`` and ``cbf_rows`` take any
#: value of their type). ``command_validity`` also has to be at least one period;
#: ``acceleration`` and ``jerk`` (lists) are checked by :meth:`FilterConfig.validate`.
FILTER_CHECKS: dict[str, Check] = {
    "method": Choice(METHODS),
    "rate_hz": _POSITIVE,
    "risk": Number(lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    "beta": Number(lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    "samples": Number(lo=1, hi=100000, integer=True, zero=True),
    "kappa": _POSITIVE,
    "margin": _NON_NEGATIVE,
    "velocity_scale": Number(lo=0.0, hi=1.0, lo_open=True),
    "latency_factor": Number(lo=1.0),
    "command_validity": Number(lo=0.0, hi=1.0),
    "tick_budget": _FRACTION,
    "joint_limit_gain": _POSITIVE,
    "joint_limit_margin": _NON_NEGATIVE,
    "fallback": _FALLBACKS,
    "moving_fallback": _FALLBACKS,
    "moving_clearance_time": _NON_NEGATIVE,
    "recovery_gain": _POSITIVE,
    "min_ball_scale": Number(lo=0.0, hi=1.0, lo_open=True),
    "ball_headroom": Number(lo=1.0),
    "step_per_clearance": _NON_NEGATIVE,
    "min_step": _NON_NEGATIVE,
    "structure": Choice(("full", "diagonal", "aligned")),
    "basis": Choice(("contacts", "samples")),
    "objective": Choice(("nominal", "clear_sample", "state")),
    "barrier_form": Choice(("exact", "linear")),
    "h_scale": _NON_NEGATIVE,
    "solver_tolerance": _POSITIVE,
    "verify_rounds": Number(lo=0, hi=20, integer=True),
    "verify_fraction": _FRACTION,
    "activation_distance": _POSITIVE,
    "controller_rate_hz": _NON_NEGATIVE,
    "lag_fraction": _FRACTION,
    "min_rate_fraction": Number(lo=0.0, hi=1.0, lo_open=True),
    "barrier_deceleration": _NON_NEGATIVE,
}
