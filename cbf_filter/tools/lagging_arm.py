"""The simulated arm of ``bench`` and ``soak`` when it limits each joint's
acceleration (``--arm-acceleration``), and the peaks of the commands it gets.

:class:`LaggingArm`: at ``rate_hz`` (1 kHz) ``v ← v + clip(u − v, ±a·h)``,
``q ← q + v·h`` (:func:`~cbf_filter.core.robot.limits.lagged_velocity`), the true
clearance checked after every step. :class:`CommandPeaks`: the peak commanded
acceleration ``max |u_k − u_{k−1}|/dt`` per joint and jerk ``max |u_k −
2u_{k−1} + u_{k−2}|/dt²`` (from rest), kept incrementally (a 100 000-tick soak
keeps no history).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from cbf_filter.core.robot.description import resolve_uri
from cbf_filter.core.robot.limits import (AccelerationLimits, lagged_velocity, limits_from_values,
                                    load_joint_limits)
from cbf_filter.core.robot.model import Robot


class CommandPeaks:
    """Peak commanded acceleration (per joint) and jerk of a command stream
    at period ``dt``, the arm at rest before the first command."""

    def __init__(self, n: int, dt: float) -> None:
        self.dt = dt
        self.u1, self.u2 = np.zeros(n), np.zeros(n)
        self.accel = np.zeros(n)  # rad/s² per joint
        self.jerk = 0.0  # rad/s³
        self.count = 0

    def add(self, u: np.ndarray) -> None:
        self.accel = np.maximum(self.accel, np.abs(u - self.u1) / self.dt)
        self.jerk = max(self.jerk, float(np.max(np.abs(u - 2 * self.u1 + self.u2))) / self.dt ** 2)
        self.u2, self.u1 = self.u1, np.asarray(u, dtype=float)
        self.count += 1

    def figures(self, acceleration: np.ndarray | None = None) -> tuple[float, float, float]:
        """``(peak acceleration, peak jerk, max_j peak_j / a_j)`` (nan when no
        command was added; the ratio nan without limits)."""
        if not self.count:
            return math.nan, math.nan, math.nan
        ratio = float(np.max(self.accel / acceleration)) if acceleration is not None else math.nan
        return float(self.accel.max()), self.jerk, ratio


class LaggingArm:
    """An arm whose joints accelerate at most ``acceleration`` (rad/s², ``inf`` = at once)."""

    rate_hz = 1000.0

    def __init__(self, acceleration: np.ndarray) -> None:
        self.a = np.asarray(acceleration, dtype=float)
        self.v = np.zeros(self.a.size)  # the velocity it executes (rad/s)
        self.over = 0  # commands beyond a·dt of the velocity the arm had

    def tick(self, q: np.ndarray, u: np.ndarray, t: float, dt: float,
             check: Callable[[np.ndarray, float], tuple[float, Any]]
             ) -> tuple[np.ndarray, float, Any]:
        """The arm under command ``u`` from ``t`` for ``dt``.

        Args:
            check: ``(q, t) -> (true clearance, what attains it)``, called after each step.
        Returns:
            ``(q, the smallest clearance, what attained it)``.
        """
        if np.any(np.abs(u - self.v) > self.a * dt * (1 + 1e-9) + 1e-12):
            self.over += 1
        steps = max(1, round(dt * self.rate_hz))
        h, h_min, worst = dt / steps, math.inf, None
        for i in range(1, steps + 1):
            self.v = lagged_velocity(self.v, u, self.a, h)
            q = q + self.v * h
            hs, what = check(q, t + i * h)
            if hs < h_min:
                h_min, worst = hs, what
        return q, h_min, worst


def plant_limits(spec: str | float, robot: Robot) -> AccelerationLimits:
    """The bench plant's limits from ``spec``: a number (rad/s², every joint;
    ``inf`` = the instant-velocity arm) or a MoveIt joint_limits.yaml file
    (``package://`` allowed; every joint of ``robot`` must be in it).

    Raises:
        ValueError: one line naming the value or the file, joint and field.
    """
    text = str(spec).strip()
    try:
        value = float(text)
    except ValueError:
        return load_joint_limits(str(resolve_uri(text)), robot.joint_names)
    if math.isinf(value) and value > 0:
        return AccelerationLimits.none(robot.n)
    return limits_from_values([value], robot.joint_names, "--arm-acceleration")


class SoakPlant:
    """The soak's arm with acceleration limits (``--arm-acceleration``): a
    :class:`LaggingArm`, the truth at each of its 1 kHz steps,
    the commands' peaks; ``told``: the filter's configuration with the limits
    (None: not told)."""

    def __init__(self, limits, told, dt: float) -> None:
        self.limits, self.told = limits, told
        self.arm = LaggingArm(limits.acceleration)
        self.peaks = CommandPeaks(limits.n, dt)

    @property
    def v(self) -> np.ndarray:
        return self.arm.v

    @classmethod
    def for_options(cls, spec: str | None, tell: bool, realtime: bool, robot,
                    cfg) -> "SoakPlant | None":
        """The plant of ``--arm-acceleration spec`` (None: none), the filter
        told when ``tell``; refused with ``--realtime``."""
        if spec is None:
            return None
        if realtime:
            raise ValueError("--arm-acceleration: simulated time only (not with --realtime)")
        lim = plant_limits(spec, robot)
        told = None
        if tell and lim.limited:
            told = replace(cfg, acceleration=tuple(lim.acceleration.tolist()),
                           jerk=tuple(lim.jerk.tolist()) if lim.has_jerk else ())
        return cls(lim, told, cfg.dt)

    def tick(self, q: np.ndarray, u: np.ndarray, t: float, dt: float, truth):
        """The arm under command ``u`` for ``dt``: ``(q, min true h, its pair)``
        (``truth``: the soak's ``Truth``, obstacles placed at each step's time)."""
        from .realtime_arm import segment_truth
        self.peaks.add(u)

        def check(x: np.ndarray, s: float):
            return segment_truth(truth.model, truth.placer, x, 0.0 * x, s, 0.0, 1)
        return self.arm.tick(q, u, t, dt, check)

    def report(self) -> dict:
        accel, jerk, _ = self.peaks.figures()
        return {"arm_acceleration": self.limits.acceleration.tolist(),
                "filter_told": self.told is not None,
                "over_acceleration_outputs": self.arm.over if self.told is not None else 0,
                "peak_accel": accel, "peak_jerk": jerk}
