"""Joint acceleration (and jerk) limits: what an arm can execute, and how it stops.

A velocity-controlled arm does not change its velocity at once: its driver
limits each joint's acceleration to ``a_j`` (and some its jerk). The limits are
robot facts, kept where MoveIt users keep them, in ``joint_limits.yaml``::

    joint_limits:
      joint_1: {has_acceleration_limits: true, max_acceleration: 8.6}

This module reads them (:func:`load_joint_limits`, :func:`limits_from_values`)
and states the motion they allow (:class:`AccelerationLimits`):

* a command may differ from the velocity the arm executes by ``a·dt`` per joint
  within a period (:meth:`~AccelerationLimits.rate_box`);
* a *synchronised stop* from ``u`` decelerates every joint in proportion, so
  the path stays on the command's line in joint space; it takes
  ``τ = max_j |u_j|/a_j`` and travels ``u·τ/2``
  (:meth:`~AccelerationLimits.braking_time`, :meth:`~AccelerationLimits.brake_step`);
* a joint at distance ``δ`` from its position limit can still stop in time
  when ``|u_j| ≤ √(2·a_j·δ)`` (:meth:`~AccelerationLimits.limit_speed`);
* the plant: ``v ← v + clip(u − v, ±a·h)`` over a step ``h``
  (:func:`lagged_velocity`, used by the mock arm and the bench), and its
  displacement over a time (:func:`lagged_travel`).

A joint with no acceleration limit has ``a_j = inf``: for it every formula
above reduces to the instant velocity change the filter assumed before.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

#: The keys of a joint's entry in MoveIt's joint_limits.yaml that are known.
JOINT_KEYS = frozenset({
    "has_position_limits", "min_position", "max_position",
    "has_velocity_limits", "max_velocity",
    "has_acceleration_limits", "max_acceleration", "min_acceleration",
    "has_deceleration_limits", "max_deceleration",
    "has_jerk_limits", "max_jerk",
    "has_effort_limits", "max_effort",
    "has_soft_limits", "k_position", "k_velocity", "soft_lower_limit", "soft_upper_limit",
    "angle_wraparound",
})
#: Top-level keys of joint_limits.yaml besides ``joint_limits``.
TOP_KEYS = frozenset({"joint_limits", "default_velocity_scaling_factor",
                      "default_acceleration_scaling_factor", "cartesian_limits"})


@dataclass(frozen=True)
class AccelerationLimits:
    """Per-joint limits in the robot's joint order.

    Attributes:
        acceleration: ``a`` (n,) rad/s², each > 0; ``inf`` = not limited.
        jerk: (n,) rad/s³, each > 0; ``inf`` = not given.
        source: where they came from (a file, ``parameter``, ``none``), for logs.
    """

    acceleration: np.ndarray
    jerk: np.ndarray
    source: str = "none"

    def __post_init__(self) -> None:
        a = np.asarray(self.acceleration, dtype=float).reshape(-1)
        j = np.asarray(self.jerk, dtype=float).reshape(-1)
        if a.shape != j.shape:
            raise ValueError(f"acceleration limits: {a.size} accelerations but {j.size} jerks")
        for name, v in (("acceleration", a), ("jerk", j)):
            if np.any(np.isnan(v)) or np.any(v <= 0):
                raise ValueError(f"acceleration limits ({self.source}): every {name} limit must "
                                 f"be > 0 (inf = none), got {v.tolist()}")
        a.setflags(write=False)
        j.setflags(write=False)
        object.__setattr__(self, "acceleration", a)
        object.__setattr__(self, "jerk", j)

    @classmethod
    def none(cls, n: int) -> "AccelerationLimits":
        """No limit on any of ``n`` joints: the instant-velocity model."""
        return cls(np.full(n, math.inf), np.full(n, math.inf), "none")

    @property
    def n(self) -> int:
        return int(self.acceleration.size)

    @property
    def limited(self) -> bool:
        """True when at least one joint's acceleration is limited."""
        return bool(np.any(np.isfinite(self.acceleration)))

    @property
    def has_jerk(self) -> bool:
        return bool(np.any(np.isfinite(self.jerk)))

    def braking_time(self, u: np.ndarray) -> float:
        """``τ = max_j |u_j|/a_j`` (s): how long a synchronised stop from ``u``
        takes at the limits (0 when no joint is limited or ``u = 0``)."""
        return float(np.max(np.abs(np.asarray(u, dtype=float)) / self.acceleration, initial=0.0))

    def stop_travel(self, u: np.ndarray, horizon: float) -> float:
        """``T + τ/2`` (s): the command ``u`` held for ``horizon = T``, then a
        synchronised stop, moves the joints by ``u·(T + τ/2)``: the length of
        the straight segment in joint space that must be verified."""
        return float(horizon) + 0.5 * self.braking_time(u)

    def rate_box(self, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(v − a·dt, v + a·dt)``: the commands the arm executing ``v`` can
        reach within ``dt`` (``±inf`` for joints without a limit)."""
        v = np.asarray(v, dtype=float)
        step = self.acceleration * float(dt)
        return v - step, v + step

    def brake_step(self, v: np.ndarray, dt: float) -> np.ndarray:
        """The velocity ``dt`` into a synchronised stop from ``v``:
        ``v·max(0, 1 − dt/τ)``; every joint's change is at most ``a_j·dt`` and
        the direction is kept. Zero at once when nothing is limited."""
        v = np.asarray(v, dtype=float)
        tau = self.braking_time(v)
        if not math.isfinite(tau) or tau <= dt:
            return np.zeros_like(v)
        return v * (1.0 - dt / tau)

    def limit_speed(self, distance: np.ndarray, hold: float = 0.0) -> np.ndarray:
        """The largest speed toward a position limit ``δ_j ≥ 0`` away from
        which joint ``j`` still stops before it, after holding the speed for
        ``hold = H`` s: the root of ``u·H + u²/(2a) = δ``,
        ``√((a·H)² + 2·a·δ) − a·H`` (``√(2·a_j·δ_j)`` for ``H = 0``; ``inf``
        without a limit; 0 at or past the limit).

        With ``H ≥ dt/2`` the bound is kept from tick to tick by the rate box:
        from ``u`` at the bound, ``u − a·dt`` meets it again ``u·dt`` closer."""
        d = np.maximum(np.asarray(distance, dtype=float), 0.0)
        a = self.acceleration
        with np.errstate(invalid="ignore"):  # inf·0 for an unlimited joint at its limit
            if hold > 0:
                out = np.sqrt((a * hold) ** 2 + 2.0 * a * d) - a * hold
            else:
                out = np.sqrt(2.0 * a * d)
        return np.where(np.isfinite(a), np.maximum(out, 0.0), math.inf)


def lagged_velocity(v: np.ndarray, u: np.ndarray, acceleration: np.ndarray, h: float) -> np.ndarray:
    """The plant: the velocity after a step ``h`` of an arm that executes ``v``
    and is commanded ``u``, ``v + clip(u − v, −a·h, a·h)`` (``a = inf``: ``u``)."""
    v = np.asarray(v, dtype=float)
    step = np.asarray(acceleration, dtype=float) * float(h)
    return v + np.clip(np.asarray(u, dtype=float) - v, -step, step)


def lagged_travel(v: np.ndarray, u: np.ndarray, acceleration: np.ndarray, t: float) -> np.ndarray:
    """The displacement over ``t`` of the plant of :func:`lagged_velocity`
    (``h → 0``) executing ``v`` and commanded ``u``: each joint moves toward
    ``u_j`` at ``a_j`` for ``s_j = min(t, |u_j − v_j|/a_j)``, then at ``u_j``,
    ``v_j·s_j + sign(u_j − v_j)·a_j·s_j²/2 + u_j·(t − s_j)`` (``a = inf``: ``u·t``)."""
    v, u = np.asarray(v, dtype=float), np.asarray(u, dtype=float)
    a = np.asarray(acceleration, dtype=float)
    du = u - v
    limited = np.isfinite(a)
    s = np.where(limited, np.minimum(t, np.abs(du) / np.where(limited, a, 1.0)), 0.0)
    ramp = np.where(limited, v * s + np.sign(du) * np.where(limited, a, 0.0) * s ** 2 / 2, 0.0)
    return ramp + u * (t - s)


def _positive(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{where}: must be a number > 0, got {value!r}")
    return float(value)


def _joint_entry(entry: Any, where: str) -> tuple[float, float]:
    """``(a, jerk)`` of one joint's entry (``inf`` where not limited)."""
    if not isinstance(entry, Mapping):
        raise ValueError(f"{where}: must be a mapping of limit keys, got {entry!r}")
    unknown = sorted(set(map(str, entry)) - JOINT_KEYS)
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown key (known: has_acceleration_limits, "
                         f"max_acceleration, has_jerk_limits, max_jerk, ...)")
    out = []
    for flag, key in (("has_acceleration_limits", "max_acceleration"),
                      ("has_jerk_limits", "max_jerk")):
        has = entry.get(flag, key in entry)
        if not isinstance(has, bool):
            raise ValueError(f"{where}.{flag}: must be true or false, got {has!r}")
        if has and key not in entry:
            raise ValueError(f"{where}.{key}: missing ({flag} is true)")
        out.append(_positive(entry[key], f"{where}.{key}") if has else math.inf)
    return out[0], out[1]


def parse_joint_limits(doc: Any, joints: Sequence[str], source: str) -> AccelerationLimits:
    """The acceleration and jerk limits of ``joints`` from a parsed
    joint_limits.yaml document.

    Args:
        doc: the YAML document (a mapping with ``joint_limits``).
        joints: the robot's joint names, in its order; each must have an entry
            (extra entries, e.g. a gripper's, are ignored).
        source: the file's name, for the error lines.
    Returns:
        the limits; a joint whose entry has no acceleration limit gets ``inf``.
    Raises:
        ValueError: one line naming the file, the joint and the field.
    """
    if not isinstance(doc, Mapping) or not isinstance(doc.get("joint_limits"), Mapping):
        raise ValueError(f"{source}: joint_limits: missing (expected MoveIt's joint_limits.yaml "
                         f"layout, joint_limits: <joint>: {{max_acceleration: ...}})")
    unknown = sorted(set(map(str, doc)) - TOP_KEYS)
    if unknown:
        raise ValueError(f"{source}: {unknown[0]}: unknown key")
    table = doc["joint_limits"]
    acc, jerk = [], []
    for name in joints:
        if name not in table:
            raise ValueError(f"{source}: joint_limits.{name}: missing (the robot's joints: "
                             f"{', '.join(joints)})")
        a, j = _joint_entry(table[name], f"{source}: joint_limits.{name}")
        acc.append(a)
        jerk.append(j)
    return AccelerationLimits(np.array(acc), np.array(jerk), source)


def load_joint_limits(path: str, joints: Sequence[str]) -> AccelerationLimits:
    """:func:`parse_joint_limits` of the YAML file ``path`` (already resolved
    from ``package://`` by the caller); ValueError naming the file on a
    missing file or bad YAML."""
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the joint limits file: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    return parse_joint_limits(doc, joints, str(path))


def limits_from_values(values: Sequence[float], joints: Sequence[str],
                       name: str = "acceleration_limits") -> AccelerationLimits:
    """Per-joint acceleration limits given as numbers: one value for every
    joint, or one per joint in the robot's order; empty = no limits.

    Raises:
        ValueError: naming ``name`` (the parameter) and the bad entry.
    """
    vals = list(values)
    n = len(joints)
    if not vals:
        return AccelerationLimits.none(n)
    if len(vals) not in (1, n):
        raise ValueError(f"{name}: need 1 value or {n} (one per joint: {', '.join(joints)}), "
                         f"got {len(vals)}")
    acc = [_positive(v, f"{name}[{joints[i] if len(vals) == n else 'all'}]")
           for i, v in enumerate(vals)]
    a = np.full(n, acc[0]) if len(acc) == 1 else np.array(acc)
    return AccelerationLimits(a, np.full(n, math.inf), "parameter")
