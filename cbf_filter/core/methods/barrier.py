"""The quadratic barrier that :mod:`.construction` builds (paper eq. 17) and
the methods and the QP evaluate: ``b(q) = ℓ · (yᵀHy + gᵀy + d)``,
``y = (q − center)/radius``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class QuadraticBarrier:
    """``b(q) = ℓ · (yᵀHy + gᵀy + d)`` with ``y = (q − center)/radius``, in
    metres of clearance above the margin (``b ≤ h − margin`` at the samples)."""

    H: np.ndarray
    g: np.ndarray
    d: float
    center: np.ndarray
    radius: float
    scale: float

    def local(self, q: np.ndarray) -> np.ndarray:
        return (np.asarray(q) - self.center) / self.radius

    def value(self, q: np.ndarray) -> float | np.ndarray:
        y = self.local(q)
        if y.ndim == 1:
            return float(self.scale * (y @ self.H @ y + self.g @ y + self.d))
        return self.scale * (np.einsum("ij,jk,ik->i", y, self.H, y) + y @ self.g + self.d)

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """``∇_q b = (ℓ/r) (2 H y + g)``."""
        y = self.local(q)
        return self.scale / self.radius * (2.0 * self.H @ y + self.g)

    @property
    def peak(self) -> float:
        """``max_y b`` in normalised units: ``d + ¼ gᵀ(−H)⁻¹g`` (< 0: B is empty)."""
        return float(self.d + 0.25 * self.g @ np.linalg.solve(-self.H, self.g))
