"""The filter: the tick (SafetyFilter), the arm's motion and track, command validity, execution, records."""

from .command import CommandPlan, ValidityProfile, command_start, hermite_sample, ramp_knots, verified_travel
from .execution import (ActiveTrajectory, ExecutionCounts, NS, queue_command, ramp_step, sample_times,
                        seconds_past)
from .safety_filter import SafetyFilter, obstacle_geometries
from .states import HELD_STATES, STATE_CODES, STATE_LEVELS, ZERO_STATES

__all__ = [
    "CommandPlan",
    "ValidityProfile",
    "command_start",
    "hermite_sample",
    "ramp_knots",
    "verified_travel",
    "ActiveTrajectory",
    "ExecutionCounts",
    "NS",
    "queue_command",
    "ramp_step",
    "sample_times",
    "seconds_past",
    "SafetyFilter",
    "obstacle_geometries",
    "HELD_STATES",
    "STATE_CODES",
    "STATE_LEVELS",
    "ZERO_STATES",
]
