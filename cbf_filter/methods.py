"""The filtering methods, one class each, behind one small interface.

* ``sampled_cbf`` — the paper (Algorithm 1 + SCB-QP): sample ``h`` in the
  reachable ball, build a quadratic barrier with SCSOS-CBF, solve the QP.
* ``linearized_sdf`` — the baseline of the paper's ref. [8]: one row
  ``∇d_p(q)·u ≥ −κ (d_p(q) − margin)`` per close pair, solved with OSQP.
* ``passthrough`` — the nominal command clipped to the limits (no safety).

Each method gets a :class:`TickInput` and returns a :class:`MethodOutput`;
``u is None`` means "could not produce a command" and the filter applies its
fallback.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .construction import BarrierBuilder, ConstructionConfig, ConstructionResult, QuadraticBarrier
from .distance import DistanceModel
from .qp import ExactBarrierQP, LinearQP
from .risk import a_posteriori_bound
from .sampling import BallSampler


@dataclass
class TickInput:
    q: np.ndarray
    u_nom: np.ndarray
    lo: np.ndarray  # per-joint command bounds (box ∩ position-limit barriers)
    hi: np.ndarray
    dt: float
    radius: float  # reachable-ball radius (rad)
    margin: float  # effective margin (m), widened for moving obstacles
    d_center: np.ndarray  # every pair's signed distance at q


@dataclass
class MethodOutput:
    u: np.ndarray | None
    path: str  # 'fast' | 'constructed' | 'passthrough' | 'failed'
    reason: str = ""
    barrier: QuadraticBarrier | None = None
    barrier_value: float = math.nan
    min_sample_h: float = math.nan
    samples: int = 0
    support: int = 0
    risk_bound: float = math.nan
    times: dict = field(default_factory=dict)
    construction: ConstructionResult | None = None


class Passthrough:
    name = "passthrough"

    def compute(self, x: TickInput) -> MethodOutput:
        return MethodOutput(np.clip(x.u_nom, x.lo, x.hi), "passthrough", "no filtering")


class SampledCBF:
    """Paper method. ``h_scale`` ℓ normalises clearances (0 = automatic:
    the largest change of any pair distance across the ball, ``r·max L_p``)."""

    name = "sampled_cbf"

    def __init__(self, distance: DistanceModel, samples: int, beta: float, kappa: float,
                 seed: int, construction: ConstructionConfig, barrier_form: str = "exact",
                 h_scale: float = 0.0, qp_tolerance: float = 1e-8) -> None:
        n = distance.robot.n
        self.distance = distance
        self.samples = samples
        self.beta = beta
        self.kappa = kappa
        self.h_scale = h_scale
        self.barrier_form = barrier_form
        self.sampler = BallSampler(n, seed)
        self.builder = BarrierBuilder(n, construction)
        self.exact_qp = ExactBarrierQP(n, qp_tolerance)
        self.linear_qp = LinearQP(n, 1)
        # Eq. (19) costs ~2 ms per new (N, k); fill the cache off the hot path
        # for every support count the program can have (≤ its variable count).
        for k in range(min(samples, self.builder.m + 1)):
            a_posteriori_bound(samples, k, beta)

    def scale_for(self, radius: float) -> float:
        if self.h_scale > 0:
            return self.h_scale
        lip = self.distance._lip
        return float(radius * (lip.max() if lip.size else 1.0)) or 1e-3

    def compute(self, x: TickInput) -> MethodOutput:
        dm = self.distance
        t0 = time.perf_counter()
        lower = dm.lower_bound(x.d_center, x.radius)
        h_c = float(np.min(x.d_center)) if x.d_center.size else math.inf
        if lower >= x.margin:
            # Certain for the whole ball (Lipschitz bound): no sample needed.
            return MethodOutput(np.clip(x.u_nom, x.lo, x.hi), "fast", "ball clear (bound)",
                                min_sample_h=lower, times={"sampling": (time.perf_counter() - t0) * 1e3})
        Y = self.sampler.unit(self.samples)
        Q = x.q + x.radius * Y
        ell = self.scale_for(x.radius)
        # Any feasible barrier has b(y) ≤ σ(1 − ‖y‖²) ≤ (1 − ‖y‖²)/√n (S-procedure,
        # σ ≤ λmin(−H) ≤ ‖H‖_F/√n): a sample whose clearance exceeds this cap
        # cannot constrain the program, so its h need not be exact.
        cap = x.margin + ell * (1.0 - np.einsum("ij,ij->i", Y, Y)) / np.sqrt(Y.shape[1])
        h = dm.batch_lazy(Q, x.q, x.d_center, dm.candidate_pairs(x.d_center, x.radius), cap)
        t1 = time.perf_counter()
        times = {"sampling": (t1 - t0) * 1e3}
        hmin = float(min(h.min(), h_c))
        if hmin >= x.margin:
            return MethodOutput(np.clip(x.u_nom, x.lo, x.hi), "fast", "all samples clear",
                                min_sample_h=hmin, samples=self.samples, times=times)
        U = None
        if self.builder.cfg.cbf_rows:
            U = np.tile(x.u_nom * x.dt / x.radius, (len(Y), 1))
        h_hat = (h - x.margin) / ell
        target = None
        if h_c < x.margin:
            # Inside the margin: aim B half-way across the ball, the way the
            # clearance grows (see BarrierBuilder.build).
            target = 0.5 * BarrierBuilder.aligned_basis(Y, h_hat)[:, 0]
        res = self.builder.build(Y, h_hat, (h_c - x.margin) / ell, x.q, x.radius, ell, U, target)
        t2 = time.perf_counter()
        times["construction"] = (t2 - t1) * 1e3
        out = MethodOutput(None, "failed", min_sample_h=hmin, samples=self.samples, times=times,
                           construction=res)
        if not res.ok:
            out.reason = f"construction: {res.status}"
            return out
        B = res.barrier
        out.barrier = B
        out.barrier_value = B.value(x.q)
        out.support = res.support
        out.risk_bound = a_posteriori_bound(self.samples, res.support, self.beta)
        gamma = min(1.0, self.kappa * x.dt)
        alpha = x.dt / x.radius
        if self.barrier_form == "exact":
            qp = self.exact_qp.solve(x.u_nom, x.lo, x.hi, B.H, B.g, B.d, alpha, gamma)
        else:
            # Conservative linear row: b(v) ≥ d + gᵀv − λmax(−H) ρ², ρ ≥ ‖v‖ on the box.
            lam = float(np.linalg.eigvalsh(-B.H).max())
            rho2 = float(np.sum((alpha * np.maximum(np.abs(x.lo), np.abs(x.hi))) ** 2))
            G = (alpha * B.g)[None, :]
            c = np.array([lam * rho2 - gamma * B.d])
            qp = self.linear_qp.solve(x.u_nom, x.lo, x.hi, G, c)
        times["qp"] = (time.perf_counter() - t2) * 1e3
        if not qp.ok:
            out.reason = f"qp: {qp.status}"
            return out
        out.u, out.path, out.reason = qp.u, "constructed", "barrier active"
        return out


class LinearizedSDF:
    """Ref. [8]: linearised signed distance of every pair closer than
    ``activation`` (m), ``∇d_p·u ≥ −κ (d_p − margin)``."""

    name = "linearized_sdf"

    def __init__(self, distance: DistanceModel, kappa: float, activation: float = 0.1,
                 max_rows: int = 32) -> None:
        self.distance = distance
        self.kappa = kappa
        self.activation = activation
        self.qp = LinearQP(distance.robot.n, max_rows)

    def compute(self, x: TickInput) -> MethodOutput:
        t0 = time.perf_counter()
        close = np.flatnonzero(x.d_center < x.margin + self.activation)
        hmin = float(np.min(x.d_center)) if x.d_center.size else math.inf
        if close.size == 0:
            return MethodOutput(np.clip(x.u_nom, x.lo, x.hi), "fast", "no pair within activation",
                                min_sample_h=hmin, times={"sampling": (time.perf_counter() - t0) * 1e3})
        d, G = self.distance.pair_gradients(x.q, close)
        kappa = min(self.kappa, 1.0 / x.dt)
        c = -kappa * (d - x.margin)
        t1 = time.perf_counter()
        qp = self.qp.solve(x.u_nom, x.lo, x.hi, G, c)
        times = {"sampling": (t1 - t0) * 1e3, "qp": (time.perf_counter() - t1) * 1e3}
        if not qp.ok:
            return MethodOutput(None, "failed", f"qp: {qp.status}", min_sample_h=hmin, times=times)
        return MethodOutput(qp.u, "constructed", f"{close.size} linearised rows",
                            min_sample_h=hmin, times=times)


METHODS = ("sampled_cbf", "linearized_sdf", "passthrough")
