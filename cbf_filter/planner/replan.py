"""Route shift: the nominal planner's answer to a deadlock (ROS-free).

A minimally-correcting filter cannot take a detour the nominal does not ask
for. Where the world differs from the one a route was planned in by more than
the free gap (a shelf 4 mm higher than planned against a 1.4 mm slot), the
nominal presses the arm against the wall and the filter, correctly, lets it
slide only along the wall: the arm stalls, safe, short of the goal. This
module is what the planner does about it: it moves the rest of the route
rigidly in the workspace.

For a shift ``δ`` (m, world frame) every remaining waypoint ``w`` becomes
``w' = IK(T(w) translated by δ)``, ``T`` the placement of the last joint
(orientation kept), solved by damped least squares from ``w`` itself:

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e,   e = (p* − p, log(R* Rᵀ)),   J in LOCAL_WORLD_ALIGNED

three steps, accepted only when the residual is below 10 µm / 1e-4 rad and
the joints are inside their limits. The shifted route is also straightened:
a joint-space line between two waypoints bows in the workspace (the shelf
scenes' insertion sags 1.8 mm, more than the slot leaves), so pass-through
points are put every ``cartesian_step`` along the straight workspace line
(translation linear, rotation geodesic) by the same IK, warm-started on the
joint-space line. A route is scored by its true clearance: the minimum
signed distance over all pairs (static obstacles and self pairs) at points
spaced ``step`` rad along the joint-space polyline from the re-entry
waypoint to the goal. The best-scoring shift of a fixed set (0 and 26
directions × ``shifts``), refined once around the best (26 directions ×
``refine``), replaces the route when it beats the current one by
``min_gain``.

The planner knows the world the filter is given (the scene, with the
trial's perturbation in the benchmark); it ignores moving obstacles, which
are gone by the time the arm gets there and are the filter's job.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pinocchio as pin

from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import obstacle_geometries


@dataclass
class ReplanConfig:
    """When and how far the follower shifts its route."""

    enabled: bool = False
    window: float = 1.0  # s: progress is judged over this window
    min_progress: float = 0.2  # stalled below this fraction of the free arm's progress
    min_travel: float = 0.02  # rad: less commanded travel in a window is no stall (a waypoint's slow end)
    shifts: tuple[float, ...] = (0.0015, 0.003, 0.0045, 0.006)  # m, per direction
    max_replans: int = 3  # per trial
    step: float = 0.01  # rad between checked points of a route
    min_gain: float = 2e-4  # m of clearance a new route must add
    goal_fraction: float = 0.5  # the shifted goal stays within this × goal_tolerance
    refine: float = 0.00075  # m: second pass around the best shift
    cartesian_step: float = 0.01  # m between pass-through points of a straightened segment
    pass_tolerance: float = 0.02  # rad: the follower switches past a pass-through point within this


def shift_directions() -> np.ndarray:
    """The 26 unit directions of a 3×3×3 grid around the origin."""
    d = np.array([v for v in itertools.product((-1, 0, 1), repeat=3) if any(v)], float)
    return d / np.linalg.norm(d, axis=1)[:, None]


class RouteShifter:
    """Shifts a joint-space route rigidly in the workspace and scores it."""

    def __init__(self, robot: Robot, distance: DistanceModel, cfg: ReplanConfig | None = None) -> None:
        self.robot = robot
        self.distance = distance
        self.cfg = cfg or ReplanConfig()
        self.joint = robot.model.getJointId(robot.joint_names[-1])
        self._data = robot.model.createData()
        self.candidates = np.vstack([np.zeros((1, 3))] + [
            shift_directions() * s for s in self.cfg.shifts])

    @classmethod
    def for_scene(cls, robot: Robot, scene, cfg: ReplanConfig | None = None) -> "RouteShifter":
        """A shifter that scores against the scene's static obstacles (and self pairs)."""
        static = [g for g, o in zip(obstacle_geometries(scene, 0.0), scene.obstacles)
                  if o.motion is None]
        return cls(robot, DistanceModel(robot, static), cfg)

    def placement(self, q: np.ndarray) -> pin.SE3:
        pin.forwardKinematics(self.robot.model, self._data, self.robot.to_pin(q))
        return self._data.oMi[self.joint].copy()

    def solve(self, q0: np.ndarray, target: pin.SE3, iterations: int = 3,
              damping: float = 1e-3) -> np.ndarray | None:
        """Joint angles near ``q0`` whose last joint is at ``target``; None if
        the residual stays above 10 µm / 1e-4 rad or a joint leaves its limits."""
        model, data, r = self.robot.model, self._data, self.robot
        q = np.array(q0, float)
        for _ in range(iterations + 1):
            qp = r.to_pin(q)
            pin.computeJointJacobians(model, data, qp)
            M = data.oMi[self.joint]
            e = np.concatenate([target.translation - M.translation,
                                pin.log3(target.rotation @ M.rotation.T)])
            if np.linalg.norm(e[:3]) < 1e-5 and np.linalg.norm(e[3:]) < 1e-4:
                return q if np.all((q >= r.lower) & (q <= r.upper)) else None
            J = pin.getJointJacobian(model, data, self.joint,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, r.idx_v]
            q = q + J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), e)
        return None

    def shifted(self, route: Sequence[np.ndarray], delta: np.ndarray,
                placements: Sequence[pin.SE3] | None = None) -> list[np.ndarray] | None:
        """Every waypoint of ``route`` with its last joint moved by ``delta`` (m).
        ``placements``: the waypoints' own :meth:`placement` (computed when None;
        :meth:`best` passes them once for all its candidates)."""
        if placements is None:
            placements = [self.placement(w) for w in route]
        out = []
        for w, M in zip(route, placements):
            q = self.solve(w, pin.SE3(M.rotation, M.translation + delta))
            if q is None:
                return None
            out.append(q)
        return out

    def straightened(self, route: Sequence[np.ndarray]) -> tuple[list[np.ndarray], list[bool]]:
        """``route`` with pass-through points on the straight workspace line of
        each segment (flag True); a segment whose IK fails stays a joint line."""
        out, through = [np.asarray(route[0], float)], [False]
        for a, b in zip(route, route[1:]):
            Ma, Mb = self.placement(a), self.placement(b)
            k = int(math.ceil(np.linalg.norm(Mb.translation - Ma.translation) / self.cfg.cartesian_step))
            mid = []
            for i in range(1, k):
                s = i / k
                q = self.solve(a + s * (b - a), pin.SE3.Interpolate(Ma, Mb, s))
                if q is None:
                    mid = []
                    break
                mid.append(q)
            out += mid + [np.asarray(b, float)]
            through += [True] * len(mid) + [False]
        return out, through

    def clearance(self, route: Sequence[np.ndarray]) -> float:
        """Minimum true clearance (m) along the joint-space polyline ``route``."""
        pts = [route[0][None, :]]
        for a, b in zip(route, route[1:]):
            k = max(1, int(math.ceil(np.linalg.norm(b - a) / self.cfg.step)))
            s = np.arange(1, k + 1)[:, None] / k
            pts.append(a + s * (b - a))
        return float(self.distance.batch(np.vstack(pts)).min())

    def best(self, route: Sequence[np.ndarray], goal: np.ndarray, goal_tolerance: float
             ) -> tuple[list[np.ndarray], list[bool], float, np.ndarray] | None:
        """The best-scoring straightened shift of ``route`` (the waypoints the
        planner was given, not pass-through points): (new route, pass-through
        flags, its clearance, δ), or None when none beats ``route`` itself by
        ``min_gain``."""
        base = self.clearance(route)
        placements = [self.placement(w) for w in route]
        best = None

        def trial(delta: np.ndarray):
            nonlocal best
            new = self.shifted(route, delta, placements)
            if new is None or np.linalg.norm(new[-1] - goal) > self.cfg.goal_fraction * goal_tolerance:
                return
            new, through = self.straightened(new)
            score = self.clearance(new)
            if best is None or score > best[2]:
                best = (new, through, score, np.array(delta, float))

        for delta in self.candidates:
            trial(delta)
        if best is not None and self.cfg.refine > 0:
            center = best[3]
            for d in shift_directions() * self.cfg.refine:
                trial(center + d)
        if best is None or best[2] < base + self.cfg.min_gain:
            return None
        return best
