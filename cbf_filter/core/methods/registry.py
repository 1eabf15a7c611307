"""The filtering methods, one class each, behind one small interface.

* ``sampled_cbf`` — the paper (Algorithm 1 + SCB-QP): sample ``h`` in the
  reachable ball, build a quadratic barrier with SCSOS-CBF, solve the QP
  (its own module, :mod:`.sampled_cbf`).
* ``linearized_sdf`` — the baseline of the paper's ref. [8]: one row
  ``∇d_p(q)·u ≥ −κ (d_p(q) − margin)`` per close pair, solved with OSQP.
* ``passthrough`` — the nominal command clipped to the limits (no safety).

The interface is :class:`~.api.Method`: a ``name`` and ``compute(tick: TickInput) ->
MethodOutput``, built from the filter's configuration by ``from_config``;
``u is None`` means "could not produce a command" and the filter applies its
fallback. A method that can also certify a straight step exactly implements
:class:`StepCertifier` (the deadline path uses it). :data:`METHOD_CLASSES`
maps each name to its class; adding a method is its class plus one entry
there and its name in :data:`.config.METHODS` (the parameter's choices;
``SafetyFilter`` follows).
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import numpy as np

from .config import METHODS, FilterConfig
from ..distance.model import DistanceModel
from .api import Method, MethodOutput, TickInput
from .qp import LinearQP, SoftLinearQP
from .sampled_cbf import SampledCBF, SampledOptions


class Passthrough:
    name: ClassVar[str] = "passthrough"

    @classmethod
    def from_config(cls, distance: DistanceModel, config: FilterConfig, samples: int) -> Passthrough:
        return cls()

    def compute(self, tick: TickInput) -> MethodOutput:
        return MethodOutput(np.clip(tick.u_nom, tick.lo, tick.hi), "passthrough", "no filtering")


class LinearizedSDF:
    """Ref. [8]: linearised signed distance of every pair closer than
    ``activation`` (m), ``∇d_p·u ≥ −κ (d_p − margin)``."""

    name: ClassVar[str] = "linearized_sdf"

    @classmethod
    def from_config(cls, distance: DistanceModel, config: FilterConfig,
                    samples: int) -> LinearizedSDF:
        return cls(distance, config.kappa, config.activation_distance)

    def __init__(self, distance: DistanceModel, kappa: float, activation: float = 0.1,
                 max_rows: int = 32, soft: bool = False) -> None:
        self.distance = distance
        self.kappa = kappa
        self.activation = activation
        self.qp = LinearQP(distance.robot.n, max_rows)
        self.soft = SoftLinearQP(distance.robot.n, max_rows) if soft else None

    def compute(self, tick: TickInput) -> MethodOutput:
        t0 = time.perf_counter()
        close = np.flatnonzero(tick.d_center < tick.margin + self.activation)
        hmin = float(np.min(tick.d_center)) if tick.d_center.size else math.inf
        if close.size == 0:
            return MethodOutput(np.clip(tick.u_nom, tick.lo, tick.hi), "fast", "no pair within activation",
                                min_sample_h=hmin, times={"sampling": (time.perf_counter() - t0) * 1e3})
        d, G = self.distance.pair_gradients(tick.q, close)
        kappa = min(self.kappa, 1.0 / tick.horizon)
        c = -kappa * (d - tick.margin)
        t1 = time.perf_counter()
        qp = self.qp.solve(tick.u_nom, tick.lo, tick.hi, G, c)
        soft = False
        if not qp.ok and self.soft is not None:
            # Recovery: when no command in the box meets every row (two close
            # pairs pulling a link apart, a gain the box cannot deliver), take
            # the one that meets them best in least squares.
            qp, soft = self.soft.solve(tick.u_nom, tick.lo, tick.hi, G, c), True
        times = {"sampling": (t1 - t0) * 1e3, "qp": (time.perf_counter() - t1) * 1e3}
        if not qp.ok:
            return MethodOutput(None, "failed", f"qp: {qp.status}", min_sample_h=hmin, times=times)
        why = f"{close.size} linearised rows" + (" (soft)" if soft else "")
        return MethodOutput(qp.u, "constructed", why, min_sample_h=hmin, times=times)


__all__ = ["LinearizedSDF", "METHOD_CLASSES", "METHODS", "Passthrough", "SampledCBF",
           "SampledOptions"]

#: Every method by its name, in the order the choices are listed.
METHOD_CLASSES: dict[str, type[Method]] = {
    cls.name: cls for cls in (SampledCBF, LinearizedSDF, Passthrough)}
if tuple(METHOD_CLASSES) != METHODS:  # the parameter's choices are declared in .config
    raise ImportError(f"config.METHODS {METHODS} must name METHOD_CLASSES {tuple(METHOD_CLASSES)}")
