"""The basis ``V`` of the barrier's structure (``H = V·diag(·)·Vᵀ`` for the
aligned structure of :class:`~.construction.BarrierBuilder`): from the
samples' least-squares gradient (:func:`aligned_basis`) or from the closest
pairs' contact normals (:func:`contact_basis`). Pure numpy, no solver.
"""

from __future__ import annotations

import math

import numpy as np


def aligned_basis(Y: np.ndarray, h_hat: np.ndarray, width: float = 0.2) -> np.ndarray:
    """Orthonormal ``V`` with ``V e₁`` = the direction in which ``ĥ`` grows,
    fitted by least squares weighted towards the low samples (the ones
    that shape the barrier): weights ``exp(−(ĥ − min ĥ)/width)``."""
    n = Y.shape[1]
    w = np.exp(-(h_hat - h_hat.min()) / width)
    X = np.empty((len(Y), n + 1))
    X[:, :n] = Y
    X[:, n] = 1.0
    coef = np.linalg.lstsq(X * w[:, None], h_hat * w, rcond=None)[0][:n]
    norm = np.linalg.norm(coef)
    V = np.eye(n)
    if norm < 1e-12:
        return V
    u = coef / norm
    u[0] -= 1.0
    uu = u @ u
    if uu > 1e-24:
        V -= 2.0 * np.outer(u, u) / uu
    return V


def contact_basis(normals: np.ndarray, min_residual: float = 0.3) -> np.ndarray | None:
    """Orthonormal ``V`` whose first columns span the given joint-space
    contact normals (rows, most important first; Gram–Schmidt, a normal
    whose part orthogonal to the previous ones is below ``min_residual`` of
    its length adds no axis), completed to a basis. ``None`` if no normal
    is usable.

    Why: in a slot between two surfaces the clearance's gradient flips
    across the slot, and a least-squares gradient of the samples points
    anywhere; the two pairs' own gradients are (anti)parallel and give the
    slot's normal. A second contact (a side wall) gives a second flat axis."""
    n = normals.shape[1] if normals.ndim == 2 else 0
    cols: list[np.ndarray] = []
    for v in normals:
        nv = float(np.linalg.norm(v))
        if not math.isfinite(nv) or nv < 1e-12:
            continue
        w = v / nv
        for c in cols:
            w = w - (c @ w) * c
        r = float(np.linalg.norm(w))
        if r >= min_residual:
            cols.append(w / r)
        if len(cols) == n:
            break
    if not cols:
        return None
    A = np.column_stack(cols)
    # Completion: the complete QR of A keeps A's span in the first columns.
    Q, R = np.linalg.qr(A, mode="complete")
    k = A.shape[1]
    Q[:, :k] *= np.sign(np.diag(R))  # first columns equal A's (|R_ii| = 1)
    return Q
