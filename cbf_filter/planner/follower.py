"""The nominal planner of the benchmark and the ``waypoint_follower`` node (ROS-free).

The paper's IV-B controller: P-control in joint space toward the next
waypoint, ``u = kp (w_k − q)``, scaled down uniformly (the direction is kept)
so that no joint exceeds ``velocity_scale`` × its velocity limit. The next
waypoint is taken when ``‖q − w_k‖ ≤ switch_tolerance`` or when the distance
to ``w_k`` has not shrunk by ``stall_progress`` for ``stall_time`` (never
past the last one). Optionally (``replan``) a deadlock is met by shifting the
rest of the route (``replan.py``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .replan import ReplanConfig, RouteShifter


@dataclass
class FollowerConfig:
    """The paper's IV-B nominal controller (same defaults as the
    ``waypoint_follower`` node)."""

    kp: float = 1.0  # 1/s
    velocity_scale: float = 0.5  # fraction of the URDF velocity limits
    switch_tolerance: float = 0.01  # rad: switch to the next waypoint within this distance
    stall_time: float = 3.0  # s without stall_progress → switch (never past the last one)
    stall_progress: float = 0.01  # rad
    replan: ReplanConfig = field(default_factory=ReplanConfig)  # route shift on a deadlock (off)


class WaypointFollower:
    """``u = kp (w_k − q)`` scaled uniformly into the velocity box, with the
    waypoint switch of paper IV-B. ROS-free; ``command(q, t)`` per tick.

    With ``cfg.replan.enabled`` and a :class:`RouteShifter`, a deadlock is
    met by shifting the rest of the route (``replan.py``): when over the last
    ``replan.window`` seconds the distance to the current waypoint shrank by
    less than ``min_progress`` × what the commands would have covered in free
    space (``Σ|u|·dt``: a free arm closes the distance at exactly ``|u|``,
    the command pointing at the waypoint), the route from the last planner
    waypoint passed on is replaced by its best-scoring shift (with
    pass-through points, approached at the speed the P-controller has for
    the rest of their segment) and followed from that shifted waypoint.
    ``goal_distance`` and ``arrived`` keep measuring against the original
    goal; the shift keeps the new goal within ``goal_fraction`` of its
    tolerance. At most ``max_replans`` decisions per run; the search
    (~130 candidate routes) takes 0.3–0.9 s, once per stall."""

    def __init__(self, waypoints: Sequence[np.ndarray], vmax: np.ndarray, continuous: np.ndarray,
                 goal_tolerance: float, cfg: FollowerConfig | None = None,
                 shifter: RouteShifter | None = None) -> None:
        if not waypoints:
            raise ValueError("follower: need at least one waypoint")
        self.waypoints = [np.asarray(w, float) for w in waypoints]
        self.goal = self.waypoints[-1].copy()
        self.through = [False] * len(self.waypoints)  # pass-through points of a replan
        self.cfg = cfg or FollowerConfig()
        self.vmax = np.asarray(vmax, float) * self.cfg.velocity_scale
        self.continuous = np.asarray(continuous, bool)
        self.goal_tolerance = goal_tolerance
        self.shifter = shifter if self.cfg.replan.enabled else None
        self.k = 0
        self.best = math.inf
        self.t_progress = 0.0
        self.replans: list[tuple[float, np.ndarray, float]] = []  # (t, δ, route clearance)
        self._hist: deque[tuple[float, float, float]] = deque()  # (t, distance, Σ|u|dt so far)
        self._travel = 0.0
        self._hist_k = 0

    def error(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        e = w - q
        c = self.continuous
        e[c] = (e[c] + math.pi) % (2 * math.pi) - math.pi
        return e

    def goal_distance(self, q: np.ndarray) -> float:
        return float(np.linalg.norm(self.error(q, self.goal)))

    def arrived(self, q: np.ndarray) -> bool:
        return self.goal_distance(q) <= self.goal_tolerance

    def command(self, q: np.ndarray, t: float) -> np.ndarray:
        c, last = self.cfg, len(self.waypoints) - 1
        e = self.error(q, self.waypoints[self.k])
        dist = float(np.linalg.norm(e))
        if dist < self.best - c.stall_progress:
            self.best, self.t_progress = dist, t
        tol = c.replan.pass_tolerance if self.through[self.k] else c.switch_tolerance
        if self.k < last and (dist <= tol or t - self.t_progress > c.stall_time):
            self.k += 1
            self.best, self.t_progress = math.inf, t
            e = self.error(q, self.waypoints[self.k])
            dist = float(np.linalg.norm(e))
        u = c.kp * e
        if self.through[self.k]:
            # Toward a pass-through point at the speed the P-controller has for
            # the rest of the way to the next planner waypoint.
            rest, j = dist, self.k
            while self.through[j]:
                rest += float(np.linalg.norm(self.waypoints[j + 1] - self.waypoints[j]))
                j += 1
            u *= rest / max(dist, 1e-9)
        ratio = float(np.max(np.abs(u) / self.vmax))
        u = u / ratio if ratio > 1.0 else u
        if self.shifter is not None and self._stalled(t, dist, u):
            self._replan(q, t)
            u = self.command(q, t)
        return u

    def _stalled(self, t: float, dist: float, u: np.ndarray) -> bool:
        """Progress to the current waypoint over the last ``replan.window``
        below ``min_progress`` of the free arm's."""
        rc = self.cfg.replan
        h = self._hist
        if self._hist_k != self.k:  # distances to another waypoint do not compare
            h.clear()
            self._hist_k = self.k
        if h:
            self._travel += float(np.linalg.norm(u)) * (t - h[-1][0])
        h.append((t, dist, self._travel))
        while h and t - h[0][0] > rc.window:
            h.popleft()
        t0, d0, s0 = h[0]
        travel = self._travel - s0
        if t - t0 < 0.9 * rc.window or travel < rc.min_travel or len(self.replans) >= rc.max_replans:
            return False
        return (d0 - dist) < rc.min_progress * travel

    def _replan(self, q: np.ndarray, t: float) -> None:
        # Re-enter from the last planner waypoint passed (pass-through points
        # of an earlier replan are not re-planned, their ends are).
        keep = [i for i in range(self.k) if not self.through[i]]
        k0 = keep[-1] if keep else 0
        fixed = [i for i in range(k0, len(self.waypoints)) if not self.through[i]]
        found = self.shifter.best([self.waypoints[i] for i in fixed], self.goal, self.goal_tolerance)
        self._hist.clear()
        if found is None:
            self.replans.append((t, np.zeros(3), math.nan))
            return  # no better route: keep pressing (the stall switch still applies)
        route, through, score, delta = found
        self.replans.append((t, delta, score))
        self.waypoints[k0:] = route
        self.through[k0:] = through
        self.k = k0
        self.best, self.t_progress = math.inf, t
