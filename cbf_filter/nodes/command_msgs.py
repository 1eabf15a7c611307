"""The filtered command as messages, each carrying how long it may act.

``Float64MultiArray`` (forward command controllers): ``data`` is one velocity
per joint; the layout says until when it is valid, on the publisher's ROS
clock, in dims a controller ignores (it checks only ``data``'s length)::

    dim[0]  label 'joints'               size n
    dim[1]  label 'valid_until_sec'      size seconds      (stride 0)
    dim[2]  label 'valid_until_nanosec'  size nanoseconds  (stride 0)

``trajectory_msgs/JointTrajectory`` (joint_trajectory_controller): the
:class:`~cbf_filter.core.filter.command.ValidityProfile` as three points that end at
rest; ``header.stamp`` is the tick time, so a trajectory that arrives late is
joined where it should be by then, and ends at the same absolute time.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from cbf_filter.core.filter.command import ValidityProfile, ramp_knots
from cbf_filter.nodes.inputs import InputError

VALID_SEC, VALID_NSEC = 'valid_until_sec', 'valid_until_nanosec'


def velocity_command(u: Sequence[float], valid_until_ns: int | None) -> Float64MultiArray:
    """One velocity per joint, with the expiry (ns, ROS clock) in the layout."""
    msg = Float64MultiArray()
    msg.data = [float(v) for v in u]
    n = len(msg.data)
    msg.layout.dim = [MultiArrayDimension(label='joints', size=n, stride=n)]
    if valid_until_ns is not None:
        sec, nsec = divmod(max(int(valid_until_ns), 0), 1_000_000_000)
        msg.layout.dim += [MultiArrayDimension(label=VALID_SEC, size=sec, stride=0),
                           MultiArrayDimension(label=VALID_NSEC, size=nsec, stride=0)]
    return msg


def joint_velocities(msg, joints: Sequence[str]) -> np.ndarray | None:
    """The velocities of ``joints`` (in that order) a ``sensor_msgs/JointState``
    carries, or None when it carries none that can be used (no velocity
    array, one of another length than ``name``, a joint missing, a NaN/Inf):
    joint_states need not have velocities."""
    names, vel = list(msg.name), list(msg.velocity)
    if not vel or len(vel) != len(names):
        return None
    index = {n: i for i, n in enumerate(names)}
    if any(j not in index for j in joints):
        return None
    v = np.array([vel[index[j]] for j in joints], dtype=float)
    return v if np.all(np.isfinite(v)) else None


def command_expiry(msg: Float64MultiArray) -> int | None:
    """The expiry (ns) a velocity command carries, or None when it has none."""
    dims = {d.label: d.size for d in msg.layout.dim}
    if VALID_SEC not in dims or VALID_NSEC not in dims:
        return None
    return int(dims[VALID_SEC]) * 1_000_000_000 + int(dims[VALID_NSEC])


def _duration(t: float) -> Duration:
    ns = int(round(t * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def trajectory_command(names: Sequence[str], q: np.ndarray, u: np.ndarray, start_ns: int,
                       profile: ValidityProfile,
                       ramp: tuple[np.ndarray, float] | None = None) -> JointTrajectory:
    """The command ``u`` from state ``q`` as a trajectory that ends at rest.

    Args:
        names: joint names, in the order of ``q`` and ``u``.
        q: the state the filter verified the step from (rad).
        u: the filtered velocity (rad/s).
        start_ns: ``header.stamp`` (ns, the publisher's ROS clock); 0 means
            "on arrival" to joint_trajectory_controller.
        profile: hold, ramp and validity.
        ramp: ``(v₀, t_r)``: the trajectory starts at velocity ``v₀`` and
            reaches ``u`` linearly over ``t_r`` s (``CommandPlan.last_ramp``);
            None: it starts at ``u``.
    """
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(start_ns), 1_000_000_000)
    msg.joint_names = list(names)
    u = np.asarray(u, dtype=float)
    times, P, V = profile.knots(np.asarray(q, dtype=float), u)
    if ramp is not None:
        times, P, V = ramp_knots(times, P, V, ramp[0], u, ramp[1])
    for t, p, v in zip(times, P, V):
        msg.points.append(JointTrajectoryPoint(positions=p.tolist(), velocities=v.tolist(),
                                               time_from_start=_duration(float(t))))
    return msg


def braking_trajectory(names: Sequence[str], q: np.ndarray, u: np.ndarray, start_ns: int,
                       tau: float) -> JointTrajectory:
    """A stop from velocity ``u`` at state ``q``: linearly to rest over ``tau``
    s (the synchronised stop at the acceleration limits, travel ``u·tau/2``:
    two knots whose cubic Hermite interpolation is exactly that ramp); at rest
    at ``q`` when ``tau`` is 0 (no limits, or ``u`` = 0)."""
    q, u = np.asarray(q, dtype=float), np.asarray(u, dtype=float)
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(start_ns), 1_000_000_000)
    msg.joint_names = list(names)
    if not (tau > 0 and np.any(u)):
        points = [(0.0, q, np.zeros_like(q))]
    else:
        points = [(0.0, q, u), (tau, q + 0.5 * tau * u, np.zeros_like(u))]
    for t, p, v in points:
        msg.points.append(JointTrajectoryPoint(positions=p.tolist(), velocities=v.tolist(),
                                               time_from_start=_duration(float(t))))
    return msg


def trajectory_arrays(msg: JointTrajectory, names: Sequence[str], what: str = 'trajectory'
                      ) -> tuple[int, np.ndarray, np.ndarray | None, np.ndarray]:
    """A JointTrajectory as arrays in the order of ``names``.

    Returns:
        ``(start_ns, times (K,), positions (K, n) or None, velocities (K, n))``;
        points without velocities get zeros (positions-only trajectories are
        refused: the arms here are velocity-driven).

    Raises:
        InputError: one line naming the field (missing joint, lengths, NaN,
        times not increasing, no points).
    """
    index = {j: i for i, j in enumerate(msg.joint_names)}
    missing = [j for j in names if j not in index]
    if missing:
        raise InputError(f'{what}: joint_names lacks {missing[0]!r}')
    if len(index) != len(msg.joint_names):
        raise InputError(f'{what}: joint_names has duplicates')
    if not msg.points:
        raise InputError(f'{what}: no points')
    order = [index[j] for j in names]
    k = len(msg.joint_names)
    times, P, V = [], [], []
    for i, pt in enumerate(msg.points):
        times.append(pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9)
        if len(pt.velocities) != k:
            raise InputError(f'{what}: points[{i}].velocities has {len(pt.velocities)} '
                             f'values, expected {k}')
        if pt.positions and len(pt.positions) != k:
            raise InputError(f'{what}: points[{i}].positions has {len(pt.positions)} '
                             f'values, expected {k}')
        V.append(np.asarray(pt.velocities, dtype=float)[order])
        P.append(np.asarray(pt.positions, dtype=float)[order] if pt.positions else None)
    t = np.asarray(times)
    if np.any(np.diff(t) <= 0):
        raise InputError(f'{what}: points[].time_from_start must increase')
    Va = np.vstack(V)
    Pa = None if any(p is None for p in P) else np.vstack(P)
    if not np.all(np.isfinite(Va)) or (Pa is not None and not np.all(np.isfinite(Pa))):
        raise InputError(f'{what}: a point has a NaN or Inf value')
    start = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return start, t, Pa, Va
