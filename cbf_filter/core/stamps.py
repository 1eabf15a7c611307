"""One clock for every input: how far a header stamp may be from this node's clock.

The ROS convention is that every stamp is on the receiving node's clock (one
machine, synchronised clocks, or ``/clock`` with ``use_sim_time``). The node
judges each joint state, cloud and nominal trajectory by its *offset*,
``clock − stamp`` (s; positive: the stamp is behind this clock), when it
arrives: an offset beyond the input's limit behind (its age limit) or
beyond ``clock_tolerance`` ahead is refused as stale, with a reason that
gives the offset. A refused message changes nothing the next one is judged
against. docs/safety.md, "Clocks", is the user's side of this.
"""
from __future__ import annotations

import math

__all__ = ['CLOCKS_DOC', 'offset_reason', 'trajectory_reason']

#: Where the user reads what a clock fault means and what to do.
CLOCKS_DOC = 'docs/safety.md#clocks'


def offset_reason(what: str, offset: float, behind: float, behind_name: str, ahead: float,
                  ahead_name: str = 'clock_tolerance') -> str | None:
    """Why a message stamped ``offset`` s behind this clock is refused, or None.

    Args:
        what: the input, as the reason names it (``'joint_states'``, ``'cloud'``).
        offset: ``clock − stamp`` [s]; negative: the stamp is ahead.
        behind: the largest offset behind accepted [s]; ``inf``: no limit.
        behind_name: the parameter that sets ``behind`` (named in the reason).
        ahead: the largest offset ahead accepted [s].
        ahead_name: the parameter that sets ``ahead``.

    Returns:
        One line with the offset, the limit and the likely cause, or None
        when the stamp is within both limits.
    """
    if offset > behind:
        return (f'{what} stamped {offset:.3f} s behind this clock ({behind_name} {behind:g} s): '
                f'delivered late, or unsynchronised clocks? see {CLOCKS_DOC}')
    if -offset > ahead:
        return (f'{what} stamped {-offset:.3f} s ahead of this clock ({ahead_name} {ahead:g} s): '
                f'unsynchronised clocks? see {CLOCKS_DOC}')
    if not math.isfinite(offset):
        return f'{what} stamp is not a finite time (offset {offset})'
    return None


def trajectory_reason(what: str, offset: float, duration: float, tolerance: float,
                      max_lead: float) -> str | None:
    """Why a trajectory stamped ``offset`` s behind this clock is refused, or None.

    A trajectory stamped ahead waits for its stamp, up to ``max_lead``
    (``nominal_max_lead``); one whose last point (``duration`` s after its
    stamp) is already more than ``tolerance`` (``clock_tolerance``) past
    would only say "at rest": it came too late to be executed.
    """
    if offset - duration > tolerance:
        return (f'{what} stamped {offset:.3f} s behind this clock, past its last point '
                f'({duration:.3f} s after the stamp; clock_tolerance {tolerance:g} s): '
                f'delivered late, or unsynchronised clocks? see {CLOCKS_DOC}')
    return offset_reason(what, offset, math.inf, '', max_lead, 'nominal_max_lead')
