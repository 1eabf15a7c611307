"""What a command may do while the arm is in contact (penetration)."""

from __future__ import annotations

import numpy as np

from ..distance.model import DistanceModel


def worsens_penetration(distance: DistanceModel, q: np.ndarray, u: np.ndarray,
                        d_center: np.ndarray) -> str:
    """In penetration the filter may only command what increases clearance
    (or stop): every penetrating pair's ``∇d_p·u`` must be ≥ 0 (first order).

    Args:
        distance: the filter's distance model (its pair offsets included).
        q: the tick's joint positions; ``u`` the command (rad/s).
        d_center: the pair distances at ``q`` less the offsets (m).
    Returns:
        The reason when ``u`` fails that, naming the pair, else ''.
    """
    bad = np.flatnonzero(d_center + distance.offset < 0.0)  # true contact
    if bad.size == 0 or not np.any(u):
        return ""
    d, G = distance.pair_gradients(q, bad)
    d = d + distance.offset[bad]
    rate = G @ u
    worst = int(np.argmin(rate))
    if rate[worst] >= 0.0:
        return ""
    p = distance.pairs[int(bad[worst])]
    return (f"in collision ({p.name_a}-{p.name_b} {d[worst] * 1e3:.1f} mm): the command "
            f"would reduce clearance")
