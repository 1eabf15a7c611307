"""filter_node: the safety filter between a planner and a velocity controller.

Subscribes ``joint_states`` and ``~/nominal_command`` (or
``~/nominal_trajectory``); every ``1/rate_hz`` s it runs ``SafetyFilter.step``
and publishes ``~/filtered_command`` (and ``~/filtered_trajectory``), plus
``~/status`` (every tick), ``/diagnostics`` and ``~/markers``, and for
recordings ``~/tick_input`` (every tick's inputs, to re-run it exactly) and
``~/run_info`` (what ran; see cbf_filter/core/filter/runinfo.py). Nothing is
commanded before both inputs have arrived; stale or refused input gives zero
velocity with the reason in diagnostics. Obstacles: the ``scene_file`` plus
live ``obstacles`` markers, and with ``cloud_topic`` a depth camera's
PointCloud2 (:mod:`cbf_filter.nodes.cloud_input`: preprocessed off the tick;
no cloud yet, a stale or a refused one: zero). See docs/ros-interface.md for the contract.

:class:`FilterBase` is the filter shared by this plain node and the managed
one (:mod:`cbf_filter.nodes.filter_lifecycle_node`): :meth:`FilterBase.open_filter`
builds the filter and its topics, :meth:`FilterBase.start_timers` starts
filtering, :meth:`FilterBase.release` destroys what the two created.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from cbf_filter.core.filter.command import hermite_sample
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
from cbf_filter.core.stamps import offset_reason, trajectory_reason
from cbf_filter.core.obstacles.scene.updates import SceneUpdater, too_many_markers
from cbf_filter.nodes.inputs import (InputError, cdr_sequence_length, check_plausible,
                                      command_vector, joint_positions, stamp_ns)
from cbf_filter.nodes.joint_gate import JointStateGate
from cbf_filter.nodes.markers import marker_updates
from cbf_filter.nodes.node_state import (CloudState, Entities, Inputs, Outputs, Settings,
                                         TickState)
from cbf_filter.nodes.command_msgs import joint_velocities, trajectory_arrays
from cbf_filter.nodes.filter_params import (FILTER_KEYS, NO_LIMITS_WARNING, PARAMS, RUNTIME,
                                            SPECS, cloud_settings, limit_config, validity)
from cbf_filter.nodes.filter_tick import TickMixin
from cbf_filter.nodes.params import StartupError, declare, dynamic_changes
from cbf_filter.nodes.process import ZeroOnExit, run
from cbf_filter.nodes.robot_config import load_limits, load_scene_param
from cbf_filter.nodes.policy import OverrunMonitor, RuntimePolicy, StateLog, reason_kind
from cbf_filter.nodes.throttle import Throttle
from cbf_filter.nodes.robot_source import report_contacts, start_robot
from cbf_filter.nodes.run_record import RunRecord

__all__ = ['PARAMS', 'FilterBase', 'FilterNode', 'main']


class FilterBase(TickMixin):
    """The filter of a node (mixed in before ``rclpy.node.Node`` or
    ``rclpy.lifecycle.LifecycleNode``). Every attribute is set here; those of
    a configured filter are None until :meth:`open_filter`. What changes
    together is kept together (:mod:`cbf_filter.nodes.node_state`):
    ``settings``, ``inputs``, ``out``, ``ticks``, ``cloud``, ``entities``."""

    def __init__(self, name: str, **node_args) -> None:  # node_args: rclpy Node's
        super().__init__(name, **node_args)
        self.p = p = declare(self, PARAMS)
        self.cloud = CloudState(cloud_settings(p))  # settings None: no cloud_topic
        if p['method'] == 'passthrough' and not p['allow_passthrough']:
            raise StartupError("parameter 'method': passthrough does not filter; it needs "
                               'allow_passthrough:=true')
        # Which run-time changes are taken; the accepted ones and what keeps
        # diagnostics at WARN, until restart.
        self.policy = RuntimePolicy(SPECS, RUNTIME, allow_passthrough=p['allow_passthrough'],
                                    allow_relaxation=p['allow_runtime_relaxation'],
                                    method=p['method'])
        self.warn = Throttle(self.get_logger())
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # Why a parameter change is refused while there is no filter (None: there is).
        self.not_ready: str | None = 'the node is waiting for its robot'
        self.add_on_set_parameters_callback(self.on_set_params)
        self.reset()

    def reset(self) -> None:
        """No filter: the state before :meth:`open_filter` and after :meth:`release`."""
        self.robot = self.filter = self.scene = None
        self.limits_source = 'none'
        self.out = Outputs()
        self.cloud = CloudState(self.cloud.settings)  # (read once, in __init__)
        self.entities = Entities()
        self.settings = Settings.from_params(self.p)
        self.inputs = Inputs()
        self.ticks = TickState(OverrunMonitor(self.settings.period), StateLog(self.warn))

    # --------------------------------------------------------------- life cycle
    def open_filter(self, robot, scene) -> None:
        """Everything that needs the robot: the filter, inputs and outputs
        (not the timers: :meth:`start_timers`). Raises :class:`StartupError`."""
        p = self.p
        p.update((k, self.get_parameter(k).value) for k in RUNTIME)  # as changed at run time
        limits = load_limits(p, robot.joint_names)
        try:
            filt = SafetyFilter(robot, scene, FilterConfig(**{k: p[k] for k in FILTER_KEYS},
                                                           command_validity=validity(p),
                                                           **limit_config(limits, p)))
        except ValueError as exc:
            raise StartupError(f'parameter {exc}') from None
        self.reset()
        self.robot, self.scene, self.filter = robot, scene, filt
        self.limits_source = limits.source  # (the core keeps the values, not the file)
        self.ticks.t0 = self.now_s()  # (reset took the settings from p as updated above)
        self.inputs.markers = SceneUpdater(scene, self.settings.max_obstacles)
        self.inputs.gate = JointStateGate(robot.joint_names, robot.velocity, robot.continuous,
                                   p['max_jump'], self.settings.timeout,
                                   foreign_clock=p['accept_foreign_clock'])
        self.settings.delay_ns = int(round(filt.config.start_delay * 1e9))
        before = self._entity_ids()
        self.out.cmd = ZeroOnExit(self, '~/filtered_command', robot.n)  # zero on the way out
        self.out.traj = self.create_publisher(JointTrajectory, '~/filtered_trajectory', 10) \
            if p['command_out_type'] == 'trajectory' else None
        self.out.status = self.create_publisher(Float64MultiArray, '~/status', 10)
        self.out.markers = self.create_publisher(MarkerArray, '~/markers', 1)
        # Depth 1: a tick that ran late must see the newest state, not a queue.
        self.create_subscription(JointState, 'joint_states', self.on_state, 1)
        self.create_subscription(Float64MultiArray, '~/nominal_command', self.on_command, 1)
        # MoveIt Servo's default output: sampled at each tick's time, by joint name.
        self.create_subscription(JointTrajectory, '~/nominal_trajectory', self.on_trajectory, 1)
        self.create_subscription(MarkerArray, 'obstacles', self.on_obstacles_raw, 10, raw=True)
        cloud_topic = self.open_cloud(robot)
        # What ran (~/run_info) and what each tick decided on (~/tick_input).
        self.out.record = RunRecord(self, {
            'state': self.resolve_topic_name('joint_states'),
            'nominal': self.resolve_topic_name('~/nominal_command'),
            'obstacles': self.resolve_topic_name('obstacles'),
            **({'cloud': cloud_topic} if cloud_topic else {}),
            'filtered_command': self.out.cmd.topic_name, 'status': self.out.status.topic_name,
            **({'filtered_trajectory': self.out.traj.topic_name} if self.out.traj else {}),
            'diagnostics': self.pub_diag.topic_name, 'markers': self.out.markers.topic_name})
        self.entities.opened = self._new_entities(before)
        self.not_ready = None

    def open_cloud(self, robot) -> str | None:
        """The cloud input when ``cloud_topic`` is set (its resolved name, else None)."""
        cloud = self.cloud
        if cloud.settings is None:
            return None
        from cbf_filter.core.distance.cloud_pairs import arm_bodies_for
        from cbf_filter.core.distance.cloud_feed import CloudFeed
        from cbf_filter.nodes.cloud_input import CloudInput
        from cbf_filter.nodes.cloud_process import CloudProcess
        topic = self.resolve_topic_name(self.p['cloud_topic'])
        kind = CloudProcess if self.p['cloud_preprocess'] == 'process' else CloudInput
        cloud.input = kind(self, topic, cloud.settings, arm_bodies_for(robot),
                           self.p['cloud_max_bytes'], self.p['cloud_best_effort'])
        cloud.feed = CloudFeed(cloud.settings.max_obstacle_speed)
        return topic

    def start_timers(self) -> None:
        """Start filtering: the tick and marker timers."""
        before = self._entity_ids()
        self.create_timer(self.settings.period, self.tick)
        if self.p['markers_rate_hz'] > 0:
            self.create_timer(1.0 / self.p['markers_rate_hz'], self.publish_markers)
        self.entities.timers = self._new_entities(before)

    def stop_timers(self) -> None:
        for destroy, entity in self.entities.timers:
            destroy(entity)
        self.entities.timers = []

    def release(self, why: str) -> None:
        """Zero velocity (once, acknowledged: :class:`ZeroOnExit`), then destroy
        the timers, subscriptions and publishers :meth:`open_filter` made."""
        if self.entities.timers_started:
            self.stop_timers()
        # After stop() the ZeroOnExit's shutdown hook (process.before_shutdown) is a no-op,
        # so destroying its publisher leaves nothing that would publish later.
        self.close()
        if self.cloud.input is not None:
            self.cloud.input.close()
        for destroy, entity in self.entities.opened:
            destroy(entity)
        self.reset()
        self.not_ready = why

    def _entity_ids(self) -> set[int]:
        return {id(e) for e in (*self.publishers, *self.subscriptions, *self.timers)}

    def _new_entities(self, before: set[int]) -> list:
        """``(destroy, entity)`` of the publishers, subscriptions and timers
        made since ``before`` (RunRecord's own included)."""
        return [(destroy, e) for entities, destroy in (
            (self.timers, self.destroy_timer), (self.subscriptions, self.destroy_subscription),
            (self.publishers, self.destroy_publisher)) for e in list(entities)
            if id(e) not in before]

    def log_started(self) -> None:
        p, n = self.p, self.robot.n
        self.get_logger().info(
            f"filtering {n} joints at {p['rate_hz']:g} Hz, method {p['method']}, "
            f"{len(self.scene)} obstacles in '{self.scene.frame}', N = {self.filter.samples}"
            + self.limits_text())
        if not self.filter.limits.limited:
            self.get_logger().warning(NO_LIMITS_WARNING)
        for why in self.policy.integrity.values():
            self.get_logger().warning(why)

    def limits_text(self) -> str:
        """The acceleration limits and controller rate, for the start-up line."""
        lim, rate = self.filter.limits, self.p['controller_rate_hz']
        if not lim.limited:
            return ''
        a = sorted(set(np.round(lim.acceleration, 4).tolist()))
        return (f"; acceleration limits {', '.join(f'{v:g}' for v in a)} rad/s² "
                f"({self.limits_source})"
                + (f', controller at {rate:g} Hz' if rate > 0 else ', continuous controller'))

    def close(self) -> None:
        """On the way out (see process.run) and on release: zero velocity, the
        last command (none without a filter: nothing was ever commanded)."""
        if self.out.cmd is not None and not self.out.cmd.stopped:
            self.publish_zero()
            self.out.cmd.stop()

    # ------------------------------------------------------------------ inputs
    def _refuse(self, key: str, exc: Exception) -> None:
        self.inputs.errors[key] = str(exc)
        self.warn.warn(f'{key}: {reason_kind(str(exc))}',  # a counter per kind of reason
                       f'refused: {exc}; commanding zero velocity until valid input')

    def _stale_stamp(self, key: str, why: str) -> None:
        """Refuse a message for its stamp: the input stays as it was (its
        newest accepted message ages on), the ticks hold the arm as stale
        with ``why`` until the next message of that input is accepted."""
        inp = self.inputs
        inp.stamp_faults[key] = why
        if key == 'state':  # (the first message too: the ticks then say why, not 'waiting')
            inp.q_time = inp.q_time or self.now_s()
        else:
            inp.u_time = inp.u_time or self.now_s()
        self.warn.warn(f'{key}: {reason_kind(why)}',
                       f'refused: {why}; commanding zero velocity until valid input')

    def on_state(self, msg: JointState) -> None:
        inp = self.inputs
        try:
            q, now = joint_positions(msg, self.robot.joint_names), self.now_s()
            stamp, clock_ns = stamp_ns(msg.header.stamp), self.get_clock().now().nanoseconds
            if stamp and stamp == inp.gate.stamp:  # a repeat: no new measurement (frozen?)
                inp.q_repeat = now
                return
            if stamp and clock_ns and not inp.gate.foreign_clock and (why := offset_reason(
                    'joint_states', (clock_ns - stamp) * 1e-9, self.settings.max_state_age,
                    'max_state_age', self.settings.clock_tolerance)) is not None:
                return self._stale_stamp('state', why)
            if not inp.gate.check(q, stamp, now):  # stamps, jumps
                inp.q_repeat = now  # same stamp again: no new measurement
                return
            if inp.q is None:
                c = self.filter.config
                report_contacts(self.get_logger(), self.robot, q, c.moving_fallback
                                if self.scene.has_moving() else c.fallback)
            inp.q, inp.q_time = q, now
            inp.v_arm = joint_velocities(msg, self.robot.joint_names)
            if self.cloud.input is not None:  # the self-filter's history (arrival when unstamped)
                self.cloud.input.add_joint_state(stamp * 1e-9 if stamp else now, q)
            # Age of the measurement when it arrived, for the state
            # prediction and max_state_age (a state delivered late is stale).
            inp.q_lag = inp.gate.lag(stamp, clock_ns)
            inp.errors.pop('state', None)
            inp.stamp_faults.pop('state', None)
        except Exception as exc:  # never crash on input
            inp.q_time = inp.q_time or self.now_s()
            self._refuse('state', exc)

    def on_command(self, msg: Float64MultiArray) -> None:
        inp = self.inputs
        try:
            inp.u_nom = command_vector(msg, self.robot.n, names=self.robot.joint_names,
                                       bound=self.settings.max_nominal * self.robot.velocity,
                                       factor=self.settings.max_nominal)
            inp.u_time, inp.u_traj, inp.u_next = self.now_s(), None, None
            inp.errors.pop('command', None)
            inp.stamp_faults.pop('command', None)
        except Exception as exc:
            inp.u_time = inp.u_time or self.now_s()
            self._refuse('command', exc)

    def on_trajectory(self, msg: JointTrajectory) -> None:
        """A nominal trajectory (joint_trajectory_controller semantics: from
        ``header.stamp``, zero = on arrival; at rest after its last point).
        Every point's velocities must pass the plausibility bound. One stamped
        ahead waits for its stamp (the previous nominal runs until then), up
        to ``nominal_max_lead``; one whose last point is already past (by more
        than ``clock_tolerance``) is refused, as is one stamped farther ahead."""
        inp = self.inputs
        try:
            start, times, pos, vel = trajectory_arrays(msg, self.robot.joint_names,
                                                       'nominal trajectory')
            for row in vel:
                check_plausible(row, self.settings.max_nominal * self.robot.velocity,
                                self.robot.joint_names, self.settings.max_nominal,
                                'nominal trajectory')
            now_ns = self.get_clock().now().nanoseconds
            if start and now_ns and (why := trajectory_reason(
                    'nominal trajectory', (now_ns - start) * 1e-9, float(times[-1]),
                    self.settings.clock_tolerance, self.p['nominal_max_lead'])) is not None:
                return self._stale_stamp('command', why)
            traj = (start or now_ns, times, pos, vel)
            if traj[0] > now_ns:  # not yet: the previous nominal (or rest) until its stamp
                inp.u_next = traj
                inp.u_nom = inp.u_nom if inp.u_nom is not None else np.zeros(self.robot.n)
            else:
                inp.u_traj, inp.u_next = traj, None
                inp.u_nom = self.nominal_at(now_ns)
            inp.u_time = self.now_s()
            inp.errors.pop('command', None)
            inp.stamp_faults.pop('command', None)
        except Exception as exc:
            inp.u_time = inp.u_time or self.now_s()
            self._refuse('command', exc)

    def nominal_at(self, stamp_ns: int) -> np.ndarray:
        """The nominal at ``stamp_ns`` (ROS clock): the velocity of the
        trajectory running then (one stamped ahead takes over at its stamp),
        else the last nominal."""
        inp = self.inputs
        if inp.u_next is not None and stamp_ns >= inp.u_next[0]:
            inp.u_traj, inp.u_next = inp.u_next, None
        if inp.u_traj is None:
            return inp.u_nom
        start, times, pos, vel = inp.u_traj
        return hermite_sample(times, pos, vel, (stamp_ns - start) * 1e-9)[1]

    def on_obstacles_raw(self, data: bytes) -> None:
        """Count the markers before paying for deserialization (~0.1 ms each):
        :func:`too_many_markers` refuses the array unread."""
        n = cdr_sequence_length(data)
        if too_many_markers(n, self.settings.max_obstacles):
            return self._refuse('obstacles', InputError(
                f'obstacles: a MarkerArray of {n} markers is more than 2 x max_obstacles '
                f'{self.settings.max_obstacles} + 1; refused as a whole, unread (the obstacles stay '
                'as they were)'))
        try:
            msg = deserialize_message(data, MarkerArray)
        except Exception as exc:
            return self._refuse('obstacles', exc)
        self.on_obstacles(msg)

    def on_obstacles(self, msg: MarkerArray) -> None:
        """One MarkerArray applied by the core's :class:`SceneUpdater` (the
        path the bag replays take too); refused markers kept as errors."""
        inp = self.inputs
        assert inp.markers is not None
        try:
            refused = inp.markers.apply(marker_updates(msg.markers, self.scene.frame))
        except Exception as exc:
            return self._refuse('obstacles', exc)
        why = inp.markers.obstacles.refused
        inp.errors.pop('obstacles', None)
        for key in [k for k in inp.errors if k.startswith('marker ')]:
            del inp.errors[key]
        inp.errors.update(('marker ' + k, reason) for k, reason in why.items())
        if refused:
            more = f' (and {len(refused) - 1} more markers)' if len(refused) > 1 else ''
            self.warn.warn('marker ' + refused[0], f'refused: {why[refused[0]]}{more}; '
                           'commanding zero velocity until valid input')
        self.scene = inp.markers.scene
        try:
            self.filter.set_scene(self.scene)
            inp.errors.pop('scene', None)
        except Exception as exc:
            self._refuse('scene', exc)

    def on_set_params(self, params) -> SetParametersResult:
        """Run-time changes: refused without a filter, else :meth:`on_set`."""
        if self.not_ready is not None:
            return SetParametersResult(successful=False, reason=self.not_ready)
        return self.on_set(params)

    def on_set(self, params) -> SetParametersResult:
        """Run-time changes, as :class:`RuntimePolicy` decides (all or none)."""
        changes, reason = dynamic_changes(PARAMS, params)
        d = self.policy.decide(self.filter.config, self.settings.timeout, changes, reason,
                               self.now_s() - self.ticks.t0)
        if d.refused:
            self.warn.warn(f'parameters {reason_kind(d.refused)}',
                           f'parameter change refused: {d.refused}')
            return SetParametersResult(successful=False, reason=d.refused)
        if d.config:
            self.filter.update_config(**d.config)
        self.settings.timeout = self.inputs.gate.timeout = d.timeout
        if d.text:
            self.get_logger().warning(f'parameters changed at run time: {d.text} ({d.kind})')
            self.ticks.diag_state = None  # publish at once
        return SetParametersResult(successful=True)

class FilterNode(FilterBase, Node):
    """The plain node: filtering from start-up (once the robot is known)."""

    def __init__(self, **node_args) -> None:  # node_args: rclpy Node's (context, namespace, ...)
        super().__init__('filter_node', **node_args)
        self.initial_scene = load_scene_param(self.p['scene_file'])
        start_robot(self, self.p, self._start, self.waiting, self.settings.diag_period)

    def _start(self, robot) -> None:
        self.open_filter(robot, self.initial_scene)
        self.start_timers()
        self.log_started()


def main(args=None) -> int:
    return run(FilterNode, 'filter_node', args)


if __name__ == '__main__':
    raise SystemExit(main())
