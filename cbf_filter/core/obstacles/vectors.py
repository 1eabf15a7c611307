"""The one check of a point or extent an obstacle source is given as numbers."""

from __future__ import annotations

import numpy as np


def finite_vector(value, size: int = 3) -> tuple[np.ndarray, bool]:
    """``(v, ok)``: ``value`` as a flat float array, and whether it has
    ``size`` entries, all finite (the caller raises its own error, naming its
    field, when not). A value that is not numbers raises numpy's ValueError."""
    v = np.asarray(value, dtype=float).reshape(-1)
    return v, v.shape == (size,) and bool(np.all(np.isfinite(v)))
