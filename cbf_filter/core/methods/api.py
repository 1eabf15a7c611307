"""What a filtering method takes and returns: :class:`TickInput`,
:class:`MethodOutput`, the :class:`Method` protocol and the optional
:class:`StepCertifier` capability (the methods themselves: :mod:`.registry`);
and :class:`FilterResult`, what the filter makes of it each tick."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from .config import FilterConfig
    from .construction import ConstructionResult, QuadraticBarrier
    from ..distance.model import DistanceModel, DistanceReport


@dataclass
class TickInput:
    q: np.ndarray
    u_nom: np.ndarray
    lo: np.ndarray  # per-joint command bounds (box ∩ position-limit barriers)
    hi: np.ndarray
    horizon: float  # T (s): the step u is held for (q_end = q + u·T)
    radius: float  # reachable-ball radius (rad)
    margin: float  # effective margin (m), widened for moving obstacles
    d_center: np.ndarray  # every pair's signed distance at q
    t: float | None = None  # the tick's time (s): keys the sampler (BallSampler.unit)
    deadline: float = math.inf  # time.perf_counter() by which the answer is due

    def late(self) -> bool:
        """The tick is out of time: a method stops and returns path 'deadline'."""
        return time.perf_counter() >= self.deadline


@dataclass(kw_only=True)
class TickFigures:
    """What a tick's samples and barrier came to: the fields a method's
    answer and the filter's result share (keyword-only, after each one's own)."""

    barrier: QuadraticBarrier | None = None  # the tick's barrier (path 'constructed' and QP failures)
    barrier_value: float = math.nan
    min_sample_h: float = math.nan
    samples: int = 0
    support: int = 0
    risk_bound: float = math.nan
    times: dict = field(default_factory=dict)
    kept: bool = False  # sampled_cbf: the previous barrier, d refitted, instead of a new one
    kept_from: QuadraticBarrier | None = None  # that previous barrier, as it was offered


@dataclass
class MethodOutput(TickFigures):
    u: np.ndarray | None
    path: str  # 'fast' | 'constructed' | 'passthrough' | 'failed' | 'deadline' (out of time)
    reason: str = ""
    construction: ConstructionResult | None = None
    end_h: float = math.nan  # sampled_cbf: exact clearance at the end point q + u·horizon (m)
    verify_rounds: int = 0  # sampled_cbf: rebuilds after a violated end point


@dataclass(kw_only=True)
class FilterResult(TickFigures):
    """Everything a user needs to see about one tick (built by keyword: a wide record)."""

    u: np.ndarray
    path: str  # 'fast' | 'constructed' | 'fallback' | 'passthrough'
    reason: str
    h: float  # true clearance at q (m)
    closest: DistanceReport | None = None
    fallbacks: int = 0
    modified: bool = False  # u differs from the nominal
    end_h: float = math.nan  # sampled_cbf: checked clearance at q + u·T, less pair offsets (m)
    q_used: np.ndarray | None = None  # the state the tick filtered (q after the prediction)
    deadlines: int = 0  # ticks so far that answered with the deadline command
    horizon: float = math.nan  # T (s): the command's full-speed horizon
    # S (s): the verified segment q + u·s, s ∈ [0, S] (T + τ/2 + P_c, command.verified_travel)
    travel: float = math.nan


class Method(Protocol):
    """A filtering method: what :class:`~..filter.safety_filter.SafetyFilter` runs every tick."""

    #: The ``method`` parameter's value that selects it.
    name: ClassVar[str]

    @classmethod
    def from_config(cls, distance: DistanceModel, config: FilterConfig, samples: int) -> Method:
        """The method for a validated configuration.

        Args:
            distance: the filter's distance model (shared, not copied).
            config: the validated filter configuration.
            samples: ``N``, the tick's sample count (``config.sample_count()``).
        """
        ...

    def compute(self, tick: TickInput) -> MethodOutput:
        """One tick: a command in ``[tick.lo, tick.hi]`` (or ``u = None``) and how it was found.

        Args:
            tick: the tick's input (state, nominal, bounds, horizon, ball, distances).

        Returns:
            The :class:`MethodOutput`; ``path`` ``'deadline'`` when it ran out of time.
        """
        ...


@runtime_checkable
class StepCertifier(Protocol):
    """Optional capability of a method: an exact check of a straight step that
    no barrier backs (the deadline path certifies a linearised step with it)."""

    def certify_step(self, tick: TickInput, u: np.ndarray) -> float:
        """The clearance (m) the step ``q → q + u·tick.horizon`` is credited with; ``u``
        must lie in ``[tick.lo, tick.hi]``."""
        ...
