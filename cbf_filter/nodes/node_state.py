"""The state of a filter node (:class:`cbf_filter.nodes.filter_node.FilterBase`)
in the groups that change together: what it read from its parameters, its
inputs, its outputs, what its ticks did, its cloud input, and the ROS entities
it made. ``FilterBase.reset`` builds them all afresh, so that a released
filter keeps nothing of the one before.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cbf_filter.nodes.process import ZeroOnExit
    from cbf_filter.nodes.run_record import RunRecord

__all__ = ['Outputs', 'Settings']


@dataclass
class Settings:
    """The parameter values the callbacks read on every message or tick,
    taken from the node's parameters when the filter is built (times in s)."""

    timeout: float  # command_timeout; an accepted run-time change replaces it
    period: float  # of the tick, 1 / rate_hz
    diag_period: float  # 1 / diagnostics_rate_hz
    max_obstacles: int
    max_nominal: float  # max_nominal_factor
    max_state_age: float
    clock_tolerance: float
    delay_ns: int = 0  # start_delay [ns]: a command starts by then

    @classmethod
    def from_params(cls, p: dict[str, Any]) -> Settings:
        return cls(p['command_timeout'], 1.0 / p['rate_hz'], 1.0 / p['diagnostics_rate_hz'],
                   p['max_obstacles'], p['max_nominal_factor'], p['max_state_age'],
                   p['clock_tolerance'])


@dataclass
class Outputs:
    """The publishers of a built filter (None before ``open_filter``) and
    its recording; ``/diagnostics`` is the node's, it reports without a filter too."""

    cmd: ZeroOnExit | None = None  # ~/filtered_command, zero on the way out
    traj: Any = None  # ~/filtered_trajectory (command_out_type trajectory only)
    status: Any = None  # ~/status
    markers: Any = None  # ~/markers
    record: RunRecord | None = None  # ~/run_info and ~/tick_input
