"""Reachable ball (paper eq. 13) and uniform samples inside it.

For ``q̇ = u`` with ``u`` in the velocity box ``|u_j| ≤ v_j`` the states
reachable in one tick ``dt`` lie in the ball ``C = BA(q_k, r)`` with::

    r = max_{u ∈ U} ‖u‖ · dt = ‖v‖ · dt

(the paper writes the squared norm; the radius is a length in joint space,
rad). ``latency_factor`` widens ``dt`` for a command that may act late.
"""

from __future__ import annotations

import numpy as np


def reachable_radius(velocity_limits: np.ndarray, dt: float, latency_factor: float = 1.0) -> float:
    """``r = ‖v_max‖ · dt · latency_factor`` (rad)."""
    v = np.asarray(velocity_limits, dtype=float)
    if dt <= 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError("reachable_radius: need dt > 0 and finite positive velocity limits")
    return float(np.linalg.norm(v) * dt * latency_factor)


class BallSampler:
    """i.i.d. uniform samples in the unit n-ball, seedable and allocation-free
    per call (the output buffer is reused; copy it to keep it).

    A uniform point in the n-ball is ``ρ^{1/n} · x/‖x‖`` with ``x`` standard
    normal and ``ρ`` uniform on [0, 1]: the radius has density ∝ ρ^{n-1}, so
    most samples sit near the rim (median radius 0.906 for n = 7, which is
    why the current configuration is added as a scenario of its own)."""

    def __init__(self, dim: int, seed: int | None = 0) -> None:
        self.dim = dim
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._key: float | None = None
        self._buf = np.empty((0, dim))

    def reseed(self, seed: int | None) -> None:
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._key = None

    def unit(self, count: int, key: float | None = None) -> np.ndarray:
        """(count, dim) uniform points in the unit ball.

        ``key`` (the tick's time): the stream is restarted from ``(seed,
        key)`` whenever the key changes, so a tick's samples depend only on
        the seed and the tick's time, not on how many ticks drew samples
        before (an offline re-run of a recorded tick draws the same
        samples). A repeated key (a caller that does not pass the time)
        continues the stream, so consecutive ticks never share samples."""
        if key is not None and self.seed is not None and key != self._key:
            # The exact bits of the time: equal floats, equal streams.
            # (default_rng's own steps, without its argument dispatch)
            self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
                [int(self.seed), int(np.float64(key).view(np.uint64))])))
            self._key = key
        if self._buf.shape[0] != count:
            self._buf = np.empty((count, self.dim))
        x = self._buf
        self.rng.standard_normal(out=x)  # (the same draws as a new array, in place)
        norms = np.linalg.norm(x, axis=1)
        norms[norms == 0.0] = 1.0
        rho = self.rng.random(count) ** (1.0 / self.dim)
        x *= (rho / norms)[:, None]
        return x
