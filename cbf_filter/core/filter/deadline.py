"""The answer of a tick out of time: the nominal, scaled until the Lipschitz
bound alone proves the whole segment clear (microseconds, no construction)."""

from __future__ import annotations

import numpy as np

from ..distance.model import DistanceModel
from ..methods.api import MethodOutput, TickInput


def lipschitz_scaled(distance: DistanceModel, tick: TickInput,
                     u_b: np.ndarray | None = None) -> MethodOutput:
    """The nominal, scaled so that the Lipschitz bound alone proves the
    segment ``q + u·[0, S]`` clear (``S = tick.horizon``).

    Every pair's distance moves by at most ``B_p(Δq) = Σ_j ρ_pj |Δq_j|`` (see
    :mod:`..distance.model`). Without acceleration limits (``u_b`` None) the command
    is ``u = s·clip(u_nom)`` and every point of the segment keeps ``d_p ≥
    margin`` when ``s·B_p(u·S) ≤ d_p(q) − margin`` for every pair:
    ``s = clip(min_p (d_p − margin)/B_p(u·S), 0, 1)`` (zero inside the margin).

    With limits zero may be out of reach; the scale runs from the braking step
    ``u_b`` (within the rate box) to ``u_n = clip(u_nom)``: ``u = u_b + s·(u_n
    − u_b)``. ``B_p`` is convex, so ``B_p(u·S) ≤ (1 − s)·B_p(u_b·S) +
    s·B_p(u_n·S)`` and ``s = clip(min_p (d_p − margin − B_p(u_b·S)) /
    (B_p(u_n·S) − B_p(u_b·S)), 0, 1)`` over the pairs whose bound grows. At
    ``s = 0`` the command is the braking step, which stays on the segment the
    previous tick verified (static obstacles). It needs only the distances
    the tick computed first, and a replay gets the same command from the
    same inputs.

    Args:
        distance: the filter's distance model (its pairs' ``ρ``).
        tick: the tick's input.
        u_b: the braking step in ``[tick.lo, tick.hi]`` (acceleration
            limits), or None (none: the scale runs from zero).
    Returns:
        A command (path ``'deadline'``) within ``[tick.lo, tick.hi]``.
    """
    u = np.clip(tick.u_nom, tick.lo, tick.hi)
    limited = u_b is not None
    u0 = u_b if u_b is not None else np.zeros_like(u)
    s = 1.0
    if distance.pairs and np.any(u != u0):
        ids = np.arange(len(distance.pairs))
        travel = distance.motion_bound(u * tick.horizon, ids)[0]
        base = distance.motion_bound(u0 * tick.horizon, ids)[0] if limited else 0.0
        slack = tick.d_center - tick.margin - base
        moving = travel > base
        if np.any(moving):
            grow = (travel - base)[moving] if limited else travel[moving]
            s = float(np.clip(np.min(slack[moving] / grow), 0.0, 1.0))
    u = u0 + s * (u - u0) if limited else s * u
    if np.any(u < tick.lo) or np.any(u > tick.hi):  # a state beyond a position limit
        u, s = u0, 0.0
    toward = "braking step + " if limited else ""
    return MethodOutput(u, "deadline", f"out of time (tick_budget): {toward}nominal x "
                        f"{s:.3f}, clear over {tick.horizon * 1e3:.3g} ms by the Lipschitz bound")
