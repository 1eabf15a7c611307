"""Obstacle motions: a translation as a function of time (scene frame) —
:class:`Sinusoid`, :class:`LinearOscillation`, :class:`CircularMotion`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SceneError


class Motion:
    """A translation of an obstacle as a function of time (scene frame).

    Subclasses implement :meth:`offset`, :meth:`max_speed` and :meth:`to_dict`.
    """

    def offset(self, t: float) -> np.ndarray:
        """Displacement (3,) from the obstacle's nominal position at time ``t`` [s]."""
        raise NotImplementedError

    def velocity(self, t: float) -> np.ndarray:
        """Linear velocity (3,) at time ``t`` [m/s]."""
        raise NotImplementedError

    def max_speed(self) -> float:
        """An upper bound on ``‖velocity(t)‖`` over all t [m/s]."""
        raise NotImplementedError

    def max_displacement(self) -> float:
        """An upper bound on ``‖offset(t)‖`` over all t [m] (for swept bounds)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """The YAML form."""
        raise NotImplementedError


@dataclass(eq=False)
class Sinusoid(Motion):
    """``offset(t) = amplitude * sin(2π f t + phase)`` per axis.

    ``phase`` is a scalar or one phase per axis, so ellipses and circles are
    sinusoids too (amplitude ``[r, r, 0]``, phase ``[π/2, 0, 0]``).
    """

    amplitude: np.ndarray
    frequency: float
    phase: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        self.amplitude = np.asarray(self.amplitude, dtype=float).reshape(3)
        self.frequency = float(self.frequency)
        ph = np.asarray(self.phase, dtype=float)
        self.phase = float(ph) if ph.ndim == 0 else ph.reshape(3)

    def offset(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(2 * math.pi * self.frequency * t + np.asarray(self.phase))

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        return self.amplitude * w * np.cos(w * t + np.asarray(self.phase))

    def max_speed(self) -> float:
        # exact for a common phase; a bound (≤ √3 too large) for per-axis phases
        return 2 * math.pi * abs(self.frequency) * float(np.linalg.norm(self.amplitude))

    def max_displacement(self) -> float:
        return float(np.linalg.norm(self.amplitude))

    def to_dict(self) -> dict:
        ph = self.phase if isinstance(self.phase, float) else self.phase.tolist()
        return {"type": "sinusoid", "amplitude": self.amplitude.tolist(),
                "frequency": self.frequency, "phase": ph}


@dataclass(eq=False)
class LinearOscillation(Motion):
    """``offset(t) = axis_unit * amplitude * sin(2π f t + phase)``."""

    axis: np.ndarray
    amplitude: float
    frequency: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        a = np.asarray(self.axis, dtype=float).reshape(3)
        n = float(np.linalg.norm(a))
        if not math.isfinite(n) or n < 1e-12:
            raise SceneError(f"linear motion axis must be a non-zero vector, got {a.tolist()}")
        self.axis = a / n
        self.amplitude = float(self.amplitude)
        self.frequency = float(self.frequency)
        self.phase = float(self.phase)

    def offset(self, t: float) -> np.ndarray:
        return self.axis * self.amplitude * math.sin(
            2 * math.pi * self.frequency * t + self.phase)

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        return self.axis * self.amplitude * w * math.cos(w * t + self.phase)

    def max_speed(self) -> float:
        return 2 * math.pi * abs(self.frequency) * abs(self.amplitude)

    def max_displacement(self) -> float:
        return abs(self.amplitude)

    def to_dict(self) -> dict:
        return {"type": "linear", "axis": self.axis.tolist(), "amplitude": self.amplitude,
                "frequency": self.frequency, "phase": self.phase}


@dataclass(eq=False)
class CircularMotion(Motion):
    """Uniform motion on a circle of ``radius`` in the plane normal to ``normal``.

    ``offset(t) = center_offset + radius (cos θ e1 + sin θ e2)``,
    ``θ = 2π f t + phase``, with ``(e1, e2, normal)`` right-handed; ``e1`` is the
    scene x axis projected onto the plane (the y axis if ``normal`` ∥ x).
    """

    radius: float
    frequency: float
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    phase: float = 0.0
    center_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        nrm = np.asarray(self.normal, dtype=float).reshape(3)
        n = float(np.linalg.norm(nrm))
        if not math.isfinite(n) or n < 1e-12:
            raise SceneError(f"circular motion normal must be a non-zero vector, got {nrm.tolist()}")
        self.normal = nrm / n
        self.radius = float(self.radius)
        self.frequency = float(self.frequency)
        self.phase = float(self.phase)
        self.center_offset = np.asarray(self.center_offset, dtype=float).reshape(3)
        ref = np.array([1.0, 0.0, 0.0])
        if abs(float(ref @ self.normal)) > 0.9:
            ref = np.array([0.0, 1.0, 0.0])
        e1 = ref - (ref @ self.normal) * self.normal
        self._e1 = e1 / np.linalg.norm(e1)
        self._e2 = np.cross(self.normal, self._e1)

    def offset(self, t: float) -> np.ndarray:
        th = 2 * math.pi * self.frequency * t + self.phase
        return self.center_offset + self.radius * (math.cos(th) * self._e1 + math.sin(th) * self._e2)

    def velocity(self, t: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency
        th = w * t + self.phase
        return self.radius * w * (-math.sin(th) * self._e1 + math.cos(th) * self._e2)

    def max_speed(self) -> float:
        return 2 * math.pi * abs(self.frequency) * abs(self.radius)

    def max_displacement(self) -> float:
        return float(np.linalg.norm(self.center_offset)) + abs(self.radius)

    def to_dict(self) -> dict:
        return {"type": "circular", "radius": self.radius, "frequency": self.frequency,
                "normal": self.normal.tolist(), "phase": self.phase,
                "center_offset": self.center_offset.tolist()}
