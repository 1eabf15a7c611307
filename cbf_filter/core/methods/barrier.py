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

    def to_vector(self) -> np.ndarray:
        """``(H row by row, g, center, d, radius, scale)``: ``n² + 2n + 3`` floats
        (``runinfo.barrier_size``), which :meth:`from_vector` reads back exactly."""
        return np.concatenate([self.H.ravel(), self.g, self.center,
                               [self.d, self.radius, self.scale]])

    @classmethod
    def from_vector(cls, v: np.ndarray) -> "QuadraticBarrier | None":
        """The barrier of :meth:`to_vector`'s layout; None for a vector of nan
        (no barrier) or of a size no ``n`` has."""
        v = np.asarray(v, dtype=float)
        n = int(round(np.sqrt(v.size + 1.0))) - 1  # n² + 2n + 3 = (n + 1)² + 2
        if n < 1 or n * n + 2 * n + 3 != v.size or not np.all(np.isfinite(v)):
            return None
        return cls(H=v[: n * n].reshape(n, n).copy(), g=v[n * n: n * n + n].copy(),
                   center=v[n * n + n: n * n + 2 * n].copy(), d=float(v[-3]),
                   radius=float(v[-2]), scale=float(v[-1]))

    @property
    def peak(self) -> float:
        """``max_y b`` in normalised units: ``d + ¼ gᵀ(−H)⁻¹g`` (< 0: B is empty)."""
        return float(self.d + 0.25 * self.g @ np.linalg.solve(-self.H, self.g))

