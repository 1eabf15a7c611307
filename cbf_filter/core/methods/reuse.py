"""Keeping a barrier across ticks: the previous tick's ``(H, g)`` with only
``d`` refitted to this tick's fresh samples, instead of a new SCSOS-CBF
program (:mod:`.construction`).

A barrier built at ``(c', r', ℓ')`` is, at this tick's ball ``(c, r, ℓ)``
(``y' = δ + (r/r')·y`` with ``δ = (c − c')/r'``)::

    b(y) = (ℓ'/ℓ)·[(r/r')² yᵀH'y + (r/r')(2H'δ + g')ᵀy + δᵀH'δ + g'ᵀδ + d']

Refitting keeps the two shape terms and chooses the largest ``d`` that
satisfies every constraint of program (17) at this tick: every fresh sample
and the centre row (``b(y_i) ≤ ĥ_i``), and the S-procedure
(``B`` inside the ball: :func:`sprocedure_cap`), with ``‖H‖_F ≤ 1``
checked. ``(H, g)`` do not depend on this tick's samples (they were drawn
for another tick), so the refit is a scenario program in one variable: its
support is at most 1 and the a-posteriori bound (19) is taken with
``k = 1`` (docs/method.md, "Keeping the barrier").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .barrier import QuadraticBarrier


@dataclass(frozen=True)
class Refit:
    """A kept barrier in this tick's frame (normalised units) and the cost of its fit."""

    H: np.ndarray
    g: np.ndarray
    d: float
    refined: int  # samples whose exact clearance the fit needed


def reframe(B: QuadraticBarrier, center: np.ndarray, radius: float, scale: float
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """``(H, g, d)`` of ``B`` in the unit ball at ``center`` with ``radius``
    and clearances in units of ``scale`` (formula in the module docstring)."""
    k = radius / B.radius
    w = B.scale / scale
    delta = (np.asarray(center) - B.center) / B.radius
    Hd = B.H @ delta
    H = (w * k * k) * B.H
    g = (w * k) * (2.0 * Hd + B.g)
    d = w * float(delta @ Hd + B.g @ delta + B.d)
    return H, g, d


def sprocedure_cap(H: np.ndarray, g: np.ndarray, epsilon: float, points: int = 96) -> float:
    """The largest ``d`` for which some ``σ ≥ ε`` makes
    ``[[−H − σI, −g/2], [−gᵀ/2, σ − d]] ⪰ 0`` (``B`` inside the unit ball), as
    certified by a grid of ``σ``: with ``λ_k``, ``g̃_k`` the eigenvalues of
    ``−H`` and ``g`` in its eigenvectors, the LMI holds iff ``σ < λ_min`` and
    ``d ≤ φ(σ) = σ − ¼ Σ g̃_k²/(λ_k − σ)``. Every grid point certifies its
    own ``φ``, so the maximum over the grid is a value the program allows
    (a lower bound of the exact cap). ``−inf`` when ``λ_min ≤ ε``."""
    lam, V = np.linalg.eigh(-H)
    lo, top = epsilon, float(lam[0])
    if not top > lo:
        return -math.inf
    gt2 = 0.25 * (V.T @ g) ** 2
    # φ is concave in σ with its maximum where ¼Σg̃²/(λ−σ)² = 1: a grid dense
    # near λ_min, where it lies when g is small.
    s = top - (top - lo) * np.geomspace(1.0, 1e-9, points)
    phi = s - (gt2[None, :] / (lam[None, :] - s[:, None])).sum(axis=1)
    return float(phi.max())


def refit_d(H: np.ndarray, g: np.ndarray, cap: float, Y: np.ndarray, h_hat: np.ndarray,
            known: np.ndarray, h_center_hat: float,
            refine: Callable[[np.ndarray], np.ndarray],
            wanted: Callable[[float], bool] | None = None) -> tuple[float, int]:
    """The largest ``d ≤ cap`` with ``yᵢᵀHyᵢ + gᵀyᵢ + d ≤ ĥᵢ`` at every row
    and ``d ≤ ĥ_c`` (the centre row), and how many rows it refined.

    Args:
        H, g: the kept shape (this tick's frame).
        cap: the S-procedure's bound on ``d`` (:func:`sprocedure_cap`).
        Y: (N, n) rows in unit-ball coordinates.
        h_hat: (N,) normalised clearances, exact where ``known``, else lower
            bounds (read, not written: ``refine`` returns the exact values).
        known: (N,) bool.
        h_center_hat: the state's normalised clearance.
        refine: exact normalised clearances of the rows it is given.
        wanted: whether a ``d`` would be of use to the caller, increasing in
            ``d``: asked first at the upper bound the exact rows give, and
            ``-inf`` is returned without refining anything when it says no.

    Returns:
        ``(d, refined)``. A row known only by a lower bound matters only while
        its bound's slack is below the best ``d`` so far; those rows are made
        exact until none is.
    """
    slack = np.asarray(h_hat, dtype=float) - (np.einsum("ij,jk,ik->i", Y, H, Y) + Y @ g)
    exact = np.asarray(known, dtype=bool).copy()
    bound = min(cap, h_center_hat)
    if exact.any():
        bound = min(bound, float(slack[exact].min()))
    if wanted is not None and not wanted(bound):
        return -math.inf, 0
    refined = 0
    while True:
        idx = np.flatnonzero(~exact & (slack < bound))
        if idx.size == 0:
            return min(bound, float(slack.min())), refined
        old = h_hat[idx]  # (a copy: refine may write the exact values into h_hat)
        slack[idx] += refine(idx) - old
        exact[idx] = True
        refined += idx.size
        bound = min(bound, float(slack[idx].min()))


class BarrierKeeper:
    """The barrier the last constructed tick used, offered to the next one
    (:meth:`offer`); the method keeps it only where it passes the nominal
    unchanged (a new barrier could not do better: the QP's objective is
    the distance to the nominal)."""

    def __init__(self, epsilon: float) -> None:
        self.epsilon = epsilon
        self.last: QuadraticBarrier | None = None

    def offer(self, center: np.ndarray, radius: float, scale: float, Y: np.ndarray,
              h_hat: np.ndarray, known: np.ndarray, h_center_hat: float,
              refine: Callable[[np.ndarray], np.ndarray],
              admits: Callable[[np.ndarray, np.ndarray, float], bool] | None = None
              ) -> Refit | None:
        """The last barrier refitted to this tick's rows (:func:`refit_d`), or
        None when there is none, it leaves ``‖H‖_F ≤ 1`` or the S-procedure at
        every ``d``, or the state is not inside it (``d ≤ 0``).

        Args:
            center, radius, scale: this tick's ball and ``ℓ``.
            Y, h_hat, known, h_center_hat, refine: its rows, as :func:`refit_d` takes them.
            admits: whether the caller can use ``(H, g, d)`` (increasing in
                ``d``): a barrier it could not use even at the largest ``d``
                the exact rows allow is refused before any row is refined.
        """
        if self.last is None:
            return None
        H, g, d0 = reframe(self.last, center, radius, scale)
        if not np.isfinite(d0) or float(np.linalg.norm(H)) > 1.0 + 1e-9:
            return None
        cap = sprocedure_cap(H, g, self.epsilon)
        if not np.isfinite(cap):
            return None
        wanted = None if admits is None else (lambda d: d > 0.0 and admits(H, g, d))
        d, refined = refit_d(H, g, cap, Y, h_hat, known, h_center_hat, refine, wanted)
        if not d > 0.0 or (admits is not None and not admits(H, g, d)):
            return None
        return Refit(H, g, d, refined)
