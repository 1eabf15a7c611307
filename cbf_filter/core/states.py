"""The tick states of ``~/status`` and the diagnostics: one table, shared by
the node, the replay tools and the docs (ROS-free)."""

from __future__ import annotations

#: ``state`` codes of ``~/status`` (and the diagnostics 'state' value).
STATE_CODES: dict[str, int] = {
    'fast': 0,          # every sample safe: u = u_nom
    'constructed': 1,   # barrier built, QP solved
    'passthrough': 2,   # method passthrough: u = u_nom (clamped)
    'fallback': 3,      # construction/QP failed: fallback command
    'stale': 4,         # command or joint state older than command_timeout: zero
    'invalid': 5,       # refused input (command, joint state, obstacle): zero
    'deadline': 6,      # out of time (tick_budget): the nominal scaled by the Lipschitz bound
}

#: States in which the node sent zero without running the filter.
HELD_STATES: tuple[str, ...] = ('stale', 'invalid')
