"""Inbound messages to the core's arrays, checked as they are converted: every
problem raises :class:`InputError` with one line naming it, so a node can
refuse the message with a throttled warning and stay up. Stateless: the
checks between consecutive joint states are :class:`~.joint_gate.JointStateGate`'s.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


class InputError(ValueError):
    """An input message that is refused; the message is one line."""


def joint_positions(msg, joints: Sequence[str]) -> np.ndarray:
    """Positions of ``joints`` (in that order) from a ``sensor_msgs/JointState``.

    Extra joints are ignored; a missing or duplicated joint name or a
    non-finite position is refused."""
    names = list(msg.name)
    pos = list(msg.position)
    if len(pos) != len(names):
        raise InputError(f'joint state has {len(names)} names but {len(pos)} positions')
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        seen: set[str] = set()
        dup = next(n for n in names if n in seen or seen.add(n))
        raise InputError(f"joint state has duplicate joint name '{dup}' "
                         f'({names.count(dup)} times)')
    missing = [j for j in joints if j not in index]
    if missing:
        raise InputError(f"joint state is missing joint '{missing[0]}'"
                         + (f' (and {len(missing) - 1} more)' if len(missing) > 1 else ''))
    q = np.array([pos[index[j]] for j in joints], dtype=float)
    bad = np.flatnonzero(~np.isfinite(q))
    if bad.size:
        raise InputError(f"joint state position of '{joints[bad[0]]}' is {q[bad[0]]}")
    return q


def command_vector(msg, n: int, what: str = 'nominal command', bound=None,
                   names: Sequence[str] = (), factor: float | None = None) -> np.ndarray:
    """A ``Float64MultiArray`` velocity command of exactly ``n`` finite values.

    ``bound`` (per joint, rad/s): a value with ``|u_j| > bound_j`` is refused as
    implausible, not clipped (``factor`` only names where the bound comes from)."""
    u = np.asarray(msg.data, dtype=float).reshape(-1)
    if u.size != n:
        raise InputError(f'{what} has {u.size} values, expected {n} (one per joint)')
    bad = np.flatnonzero(~np.isfinite(u))
    if bad.size:
        raise InputError(f'{what} value {bad[0]} is {u[bad[0]]}')
    if bound is not None:
        check_plausible(u, bound, names, factor, what)
    return u


def check_plausible(u: np.ndarray, bound: np.ndarray, names: Sequence[str] = (),
                    factor: float | None = None, what: str = 'nominal command') -> None:
    """Refuse (not clip) a velocity with ``|u_j| > bound_j`` as implausible;
    ``factor`` only names where the bound comes from."""
    over = np.flatnonzero(np.abs(u) > bound)
    if over.size:
        j = over[0]
        joint = f" ({names[j]})" if j < len(names) else ''
        src = f'max_nominal_factor {factor:g} x the velocity limit, ' if factor else ''
        raise InputError(f'{what} value {j}{joint} is {u[j]:.6g} rad/s, beyond the '
                         f'plausibility bound ({src}{bound[j]:.6g} rad/s)')


def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` in integer nanoseconds (0 = unstamped)."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def cdr_sequence_length(data: bytes) -> int | None:
    """The length of a serialized message's first field when that is a
    sequence (``MarkerArray.markers``), read from the CDR bytes without
    deserializing; None for an encoding other than plain CDR (XCDR1)."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        return None
    return int.from_bytes(data[4:8], 'little' if data[1] == 1 else 'big')
