"""The tick states of ``~/status`` and the diagnostics: one table, shared by
the node, the replay tools and the docs (ROS-free)."""

from __future__ import annotations

#: ``state`` codes of ``~/status`` (and the diagnostics 'state' value).
STATE_CODES: dict[str, int] = {
    'fast': 0,          # every sample safe: u = u_nom
    'constructed': 1,   # barrier built, QP solved
    'passthrough': 2,   # method passthrough: u = u_nom (clamped)
    'fallback': 3,      # construction/QP failed: fallback command
    'stale': 4,         # command, joint state or cloud too old (command_timeout, cloud_timeout): zero
    'invalid': 5,       # refused input (command, joint state, obstacle, cloud): zero
    'deadline': 6,      # out of time (tick_budget): the nominal scaled by the Lipschitz bound
    'waiting': 7,       # a configured input (cloud_topic) has not arrived yet: zero
    'late': 8,          # the trajectory would have been published after its start: zero
}

#: States in which the node sent zero without running the filter.
HELD_STATES: tuple[str, ...] = ('stale', 'invalid', 'waiting')

#: States in which the node sent zero whatever the filter answered (a replay sends zero too).
ZERO_STATES: tuple[str, ...] = HELD_STATES + ('late',)

#: Diagnostic level of each state (0 OK, 1 WARN, 2 ERROR).
STATE_LEVELS: dict[str, int] = {
    'fast': 0, 'constructed': 0, 'passthrough': 1, 'fallback': 1, 'stale': 1, 'invalid': 2,
    'waiting': 1, 'deadline': 1, 'late': 1}
