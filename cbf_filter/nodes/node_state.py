"""The state of a filter node (:class:`cbf_filter.nodes.filter_node.FilterBase`)
in the groups that change together: what it read from its parameters, its
inputs, its outputs, what its ticks did, its cloud input, and the ROS entities
it made. ``FilterBase.reset`` builds them all afresh, so that a released
filter keeps nothing of the one before.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # (the cloud's modules are imported only when there is a cloud_topic)
    import numpy as np

    from cbf_filter.core.distance.cloud_feed import CloudFeed
    from cbf_filter.core.distance.cloud_monitor import CloudSettings
    from cbf_filter.core.obstacles.scene.updates import SceneUpdater
    from cbf_filter.nodes.joint_gate import JointStateGate
    from cbf_filter.nodes.policy import OverrunMonitor, StateLog
    from cbf_filter.nodes.process import ZeroOnExit
    from cbf_filter.nodes.run_record import RunRecord

__all__ = ['CloudState', 'Entities', 'Inputs', 'Outputs', 'Settings', 'TickState']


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
class Inputs:
    """The newest accepted joint state and nominal, their arrival [s, ROS
    clock], and why an input is refused. None: nothing accepted yet."""

    gate: JointStateGate | None = None  # the joint states' stamp and jump checks
    markers: SceneUpdater | None = None  # the live obstacles applied to the scene
    q: np.ndarray | None = None
    u_nom: np.ndarray | None = None
    q_time: float | None = None
    u_time: float | None = None
    # The joint state's velocities when it carries valid ones (the core
    # advances them over the state's age: SafetyFilter.step's v_arm).
    v_arm: np.ndarray | None = None
    q_repeat: float = -math.inf  # arrival of the last joint state that did not advance
    q_lag: float = 0.0  # the state's age when it arrived (JointStateGate.lag)
    u_traj: tuple | None = None  # (start ns, times, positions, velocities) of the newest one
    u_next: tuple | None = None  # a nominal trajectory stamped ahead, until its start
    # Refused for their stamps (held as stale): 'state' / 'command' -> reason.
    stamp_faults: dict[str, str] = field(default_factory=dict)
    # Refused outright: 'command' / 'state' / 'obstacles' / 'scene' / 'marker <key>' -> reason.
    errors: dict[str, str] = field(default_factory=dict)


@dataclass
class Outputs:
    """The publishers of a built filter (None before ``open_filter``) and
    its recording; ``/diagnostics`` is the node's, it reports without a filter too."""

    cmd: ZeroOnExit | None = None  # ~/filtered_command, zero on the way out
    traj: Any = None  # ~/filtered_trajectory (command_out_type trajectory only)
    status: Any = None  # ~/status
    markers: Any = None  # ~/markers
    record: RunRecord | None = None  # ~/run_info and ~/tick_input


@dataclass
class TickState:
    """What the ticks did: the state each decided on and what diagnostics
    and markers report of them."""

    overruns: OverrunMonitor
    state_log: StateLog
    t0: float = 0.0  # the ROS time [s] the filter counts step's t from
    state: str = 'waiting'
    diag_state: str | None = None  # the state diagnostics last published (None: publish)
    next_diag: float = 0.0  # when they publish again in the same state
    min_h: float = math.inf  # the least clearance any tick had
    step_inputs: tuple[float, float] = (math.nan, math.nan)  # (state age, horizon) of the step
    last: Any = None  # the newest step result (its closest pair for the markers)


@dataclass
class CloudState:
    """The depth camera's cloud, when ``cloud_topic`` is set (else all None)."""

    settings: CloudSettings | None  # the node's for its life, from its parameters
    input: Any = None  # CloudInput or CloudProcess: the preprocessed clouds
    feed: CloudFeed | None = None  # what gives the filter its cloud (set_cloud)
    snap: Any = None  # the CloudSnapshot the current tick uses
    used: tuple[float, float, np.ndarray] | None = None  # its record: (stamp, t, q)


@dataclass
class Entities:
    """``(destroy, entity)`` of the ROS entities the filter made, to destroy
    them again: those of ``open_filter`` and those of ``start_timers``."""

    opened: list[tuple[Callable, Any]] = field(default_factory=list)
    timers: list[tuple[Callable, Any]] = field(default_factory=list)

    @property
    def timers_started(self) -> bool:
        """``start_timers`` made the tick timer (and not ``stop_timers`` since)."""
        return bool(self.timers)
