"""filter_node: the safety filter between a planner and a velocity controller.

Subscribes ``joint_states`` and ``~/nominal_command``; every ``1/rate_hz`` s
it runs ``SafetyFilter.step`` and publishes ``~/filtered_command``, plus
``~/status`` (every tick), ``/diagnostics`` and ``~/markers``, and for
recordings ``~/tick_input`` (every tick's inputs, to re-run it exactly) and
``~/run_info`` (what ran; see cbf_filter/core/runinfo.py). Nothing is
commanded before both inputs have arrived; stale or refused input gives zero
velocity with the reason in diagnostics. Obstacles: the ``scene_file`` plus
live ``obstacles`` markers. See README.md, "ROS interface", for the contract.
"""
from __future__ import annotations

import dataclasses
import math
import re
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from trajectory_msgs.msg import JointTrajectory

from cbf_filter.core.command import ValidityProfile
from cbf_filter.nodes import convert as cv
from cbf_filter.core.command import hermite_sample
from cbf_filter.nodes.command_msgs import trajectory_arrays, trajectory_command, velocity_command
from cbf_filter.nodes.params import (Param, StartupError, Throttle, ZeroOnExit, declare,
                                     dynamic_changes, load_scene_param, loosens, robot_params,
                                     run, value_text)
from cbf_filter.nodes.realtime import set_thread_priority
from cbf_filter.nodes.robot_source import report_contacts, start_robot
from cbf_filter.core.safety_filter import FilterConfig, SafetyFilter
from cbf_filter.nodes.run_record import RunRecord

_D = FilterConfig()
PARAMS = (
    *robot_params('Joint order of the commands; empty = the URDF\'s movable joints'),
    Param('scene_file', '', 'Scene name (config/scenes/<name>.yaml) or YAML path; empty = no '
          'static obstacles'),
    Param('method', _D.method, 'Filter method', choices=('sampled_cbf', 'linearized_sdf',
                                                         'passthrough'), dynamic=True,
          stricter=('passthrough', 'linearized_sdf|sampled_cbf')),
    Param('allow_passthrough', False, 'Allow method passthrough (no filtering: benchmarks); '
          'diagnostics stay at WARN once it was used'),
    Param('allow_runtime_relaxation', False, 'Allow run-time parameter changes that loosen '
          'the filter (otherwise only stricter values are taken); diagnostics stay at WARN '
          'once one was taken'),
    Param('rate_hz', _D.rate_hz, 'Filter tick rate (dt = 1/rate_hz)', 'Hz', 1.0, 1000.0),
    Param('risk', _D.risk, 'Target violation probability; sets the sample count when '
          'samples = 0', '1', 0.0, 1.0, True, True, dynamic=True, stricter='lower'),
    # 'higher' compares the sample counts used: 0 stands for the count from risk.
    Param('samples', _D.samples, 'Samples per tick; 0 = from risk (Lemma 3)', '', 0, 100000,
          dynamic=True, stricter='higher'),
    Param('beta', _D.beta, 'Confidence parameter of the scenario bound', '1', 0.0, 1.0,
          True, True),
    Param('kappa', _D.kappa, 'CBF gain (class-K slope); kappa*dt is capped at 1', '1/s',
          0.0, 1e6, open_lo=True, dynamic=True, stricter='lower'),
    Param('margin', _D.margin, 'Safe set is h >= margin', 'm', 0.0, 1.0),
    Param('velocity_scale', _D.velocity_scale, 'Fraction of the URDF velocity limits', '1',
          0.0, 1.0, open_lo=True, dynamic=True, stricter='lower'),
    Param('latency_factor', _D.latency_factor, 'Reachable ball uses dt * latency_factor', '1',
          1.0, 100.0),
    Param('command_validity', 0.0, 'How long a command may act: the horizon it is verified '
          'for; ~/filtered_trajectory comes to rest by then and ~/filtered_command carries '
          'the expiry (at least one period); 0 = 3 periods', 's', 0.0, 1.0),
    Param('tick_budget', 0.8, 'Fraction of the period a tick may compute; past it the tick '
          'answers on time with the nominal scaled by the Lipschitz bound (state deadline); '
          '0 = no deadline', '1', 0.0, 1.0),
    Param('command_out_type', 'trajectory', 'Command output: trajectory publishes '
          '~/filtered_trajectory (JointTrajectory, for joint_trajectory_controller) besides '
          '~/filtered_command; velocity publishes ~/filtered_command only (Float64MultiArray, '
          'for a forward command controller behind command_watchdog)',
          choices=('trajectory', 'velocity')),
    Param('thread_priority', 0, 'SCHED_FIFO priority of the node\'s thread when the system '
          'permits (one WARN line when not); 0 = off', '', 0, 99),
    Param('seed', _D.seed, 'Sampler seed', '', 0, 2**31 - 1),
    Param('fallback', _D.fallback, 'Command when the method fails: zero, or recover (one '
          'linearised-SDF step away, else zero)', choices=('zero', 'recover')),
    Param('moving_fallback', _D.moving_fallback, 'The fallback when the scene has moving '
          'obstacles (a stopped arm can still be hit)', choices=('zero', 'recover')),
    Param('recovery_gain', _D.recovery_gain, 'recover: the step away asks for d_dot >= '
          'gain x (margin - d) per close pair (soft when the box cannot)', '1/s', 0.0, 1e6,
          open_lo=True),
    Param('moving_clearance_time', _D.moving_clearance_time, 'Moving obstacles: also keep '
          'the distance they travel in this time (at their speed bound)', 's', 0.0, 10.0),
    Param('verify_rounds', _D.verify_rounds, 'sampled_cbf: rebuilds with the failing point of '
          'the QP step (its end point, or a dip inside it) added as a sample', '', 0, 20),
    Param('verify_fraction', _D.verify_fraction, 'sampled_cbf: the end point is accepted '
          'when its clearance is at least this x margin', '1', 0.0, 1.0),
    Param('min_ball_scale', _D.min_ball_scale, 'sampled_cbf: smallest scale of the input set '
          'and reachable ball, which follow the nominal speed (1 = the paper\'s fixed ball)',
          '1', 0.0, 1.0, open_lo=True),
    Param('step_per_clearance', _D.step_per_clearance, 'sampled_cbf: near obstacles a body '
          'moves at most this x clearance + 1 mm per tick; 0 = off', '1', 0.0, 100.0),
    Param('structure', _D.structure, 'Barrier Hessian structure',
          choices=('full', 'diagonal', 'aligned')),
    Param('barrier_form', _D.barrier_form, 'QP barrier row: exact (SOCP) or conservative '
          'linear (OSQP)', choices=('exact', 'linear')),
    Param('activation_distance', _D.activation_distance, 'linearized_sdf: pairs closer than '
          'this get a row', 'm', 0.0, 10.0, open_lo=True),
    Param('command_timeout', 0.1, 'Zero output when the nominal command or joint state is '
          'older than this', 's', 0.0, 10.0, open_lo=True, dynamic=True, stricter='lower'),
    Param('diagnostics_rate_hz', 5.0, 'Rate of /diagnostics (also sent on every state '
          'change)', 'Hz', 0.1, 100.0),
    Param('markers_rate_hz', 10.0, 'Rate of ~/markers; 0 = off', 'Hz', 0.0, 100.0),
    Param('max_nominal_factor', 10.0, 'Refuse (not clip) a nominal command whose magnitude '
          'on a joint exceeds this times its URDF velocity limit', '1', 1.0, 1e6),
    Param('max_jump', 0.2, 'Refuse a joint state moving a joint by more than this + 3 x '
          'velocity limit x elapsed since the last accepted one', 'rad', 0.0, 10.0),
    Param('max_obstacles', 256, 'Refuse an obstacles MarkerArray that would make more '
          'obstacles than this (scene_file + markers)', '', 1, 100000),
)
_FILTER_KEYS = ('method', 'rate_hz', 'risk', 'samples', 'beta', 'kappa', 'margin',
                'velocity_scale', 'latency_factor', 'seed', 'fallback', 'structure',
                'barrier_form', 'activation_distance', 'min_ball_scale', 'step_per_clearance',
                'moving_fallback', 'recovery_gain', 'moving_clearance_time', 'verify_rounds',
                'verify_fraction', 'tick_budget')  # (+ command_validity, resolved)
_LEVEL = {'fast': 0, 'constructed': 0, 'passthrough': 1, 'fallback': 1, 'stale': 1,
          'invalid': 2, 'waiting': 1, 'deadline': 1}
_SPECS = {s.name: s for s in PARAMS}
VALIDITY_PERIODS = 3  # command_validity 0: this many periods
_RUNTIME = tuple(s.name for s in PARAMS if s.dynamic)


def _kind(reason: str) -> str:
    """A reason without its numbers: the log is throttled per kind of reason."""
    return re.sub(r'\d+(\.\d*)?(e[-+]?\d+)?', '#', reason)


class FilterNode(Node):
    def __init__(self, **node_args) -> None:  # node_args: rclpy Node's (context, namespace, ...)
        super().__init__('filter_node', **node_args)
        self.p = p = declare(self, PARAMS)
        if p['method'] == 'passthrough' and not p['allow_passthrough']:
            raise StartupError("parameter 'method': passthrough does not filter; it needs "
                               'allow_passthrough:=true')
        self.allow_passthrough = p['allow_passthrough']
        self.allow_relaxation = p['allow_runtime_relaxation']
        # Accepted run-time changes and what keeps diagnostics at WARN, until restart.
        self.runtime_changes: list[str] = []
        self.integrity: dict[str, str] = {}
        if p['method'] == 'passthrough':
            self.integrity['passthrough'] = 'started unfiltered (method passthrough)'
        self.scene = load_scene_param(p['scene_file'])
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # No parameter change before the robot is known (it would be lost).
        self._early = lambda _: SetParametersResult(successful=False,
                                                    reason='the node is waiting for its robot')
        self.add_on_set_parameters_callback(self._early)
        start_robot(self, p, self._start, self.waiting, 1.0 / p['diagnostics_rate_hz'])

    def _start(self, robot) -> None:
        """Everything that needs the robot: the filter, inputs and outputs."""
        p, self.robot = self.p, robot
        self.remove_on_set_parameters_callback(self._early)
        validity = p['command_validity'] or VALIDITY_PERIODS / p['rate_hz']
        try:
            self.filter = SafetyFilter(self.robot, self.scene,
                                       FilterConfig(**{k: p[k] for k in _FILTER_KEYS},
                                                    command_validity=validity))
        except ValueError as exc:
            raise StartupError(f'parameter {exc}') from None
        self.timeout, self.t0, n = p['command_timeout'], time.monotonic(), self.robot.n
        self.q = self.u_nom = self.q_time = self.u_time = self.last = None
        self.q_repeat = -math.inf  # arrival of the last joint state that did not advance
        self.errors: dict[str, str] = {}  # 'command' / 'state' / 'marker <key>' -> reason
        self.markers = cv.MarkerSet({o.name: o for o in self.scene.obstacles})
        self.max_obstacles, self.max_nominal = p['max_obstacles'], p['max_nominal_factor']
        self.gate = cv.JointStateGate(self.robot.joint_names, self.robot.velocity,
                                      self.robot.continuous, p['max_jump'], self.timeout)
        self.period, self.overruns, self.overrun = 1.0 / p['rate_hz'], 0, ''
        # The command's validity: the trajectory ends at rest by then, the
        # velocity array carries its expiry, and the filter verified that long.
        self.profile = ValidityProfile(validity, self.period)
        self.budget = p['tick_budget'] * self.period or math.inf
        self.last_overrun_ms = math.nan
        self.state, self.min_h, self.next_diag = 'waiting', math.inf, 0.0
        self.warn = Throttle(self.get_logger())
        self.pub_cmd = ZeroOnExit(self, '~/filtered_command', n)  # zero on the way out
        self.pub_traj = self.create_publisher(JointTrajectory, '~/filtered_trajectory', 10) \
            if p['command_out_type'] == 'trajectory' else None
        self.pub_status = self.create_publisher(Float64MultiArray, '~/status', 10)
        self.pub_markers = self.create_publisher(MarkerArray, '~/markers', 1)
        # Depth 1: a tick that ran late must see the newest state, not a queue.
        self.q_lag = 0.0
        self.create_subscription(JointState, 'joint_states', self.on_state, 1)
        self.create_subscription(Float64MultiArray, '~/nominal_command', self.on_command, 1)
        # MoveIt Servo's default output: sampled at each tick's time, by joint name.
        self.u_traj = None  # (start ns, times, positions, velocities) of the newest one
        self.create_subscription(JointTrajectory, '~/nominal_trajectory', self.on_trajectory, 1)
        self.create_subscription(MarkerArray, 'obstacles', self.on_obstacles_raw, 10, raw=True)
        self.add_on_set_parameters_callback(self.on_set)
        # What ran (~/run_info) and what each tick decided on (~/tick_input).
        self.run_record = RunRecord(self, {
            'state': self.resolve_topic_name('joint_states'),
            'nominal': self.resolve_topic_name('~/nominal_command'),
            'obstacles': self.resolve_topic_name('obstacles'),
            'filtered_command': self.pub_cmd.topic_name, 'status': self.pub_status.topic_name,
            **({'filtered_trajectory': self.pub_traj.topic_name} if self.pub_traj else {}),
            'diagnostics': self.pub_diag.topic_name, 'markers': self.pub_markers.topic_name})
        self.diag_period = 1.0 / p['diagnostics_rate_hz']
        self.create_timer(self.period, self.tick)
        if p['markers_rate_hz'] > 0:
            self.create_timer(1.0 / p['markers_rate_hz'], self.publish_markers)
        self.get_logger().info(
            f"filtering {n} joints at {p['rate_hz']:g} Hz, method {p['method']}, "
            f"{len(self.scene)} obstacles in '{self.scene.frame}', N = {self.filter.samples}")
        for why in self.integrity.values():
            self.get_logger().warning(why)
        set_thread_priority(p['thread_priority'], self.get_logger())

    def close(self) -> None:
        """On the way out (see params.run): zero velocity, the last command
        (none while waiting for the robot: nothing was ever commanded)."""
        if hasattr(self, 'pub_cmd'):
            if self.pub_traj is not None and self.q is not None and not self.pub_cmd.stopped:
                self.publish_command(np.zeros(self.robot.n), self.q,
                                     self.get_clock().now().nanoseconds)
            self.pub_cmd.stop()

    # ------------------------------------------------------------------ inputs
    def _refuse(self, key: str, exc: Exception) -> None:
        self.errors[key] = str(exc)
        self.warn.warn(key, f'refused: {exc}; commanding zero velocity until valid input')

    def on_state(self, msg: JointState) -> None:
        try:
            q, now = cv.joint_positions(msg, self.robot.joint_names), time.monotonic()
            stamp = cv.stamp_ns(msg.header.stamp)
            if not self.gate.check(q, stamp, now):  # stamps, jumps
                self.q_repeat = now  # same stamp again: no new measurement
                return
            if self.q is None:
                c = self.filter.config
                report_contacts(self.get_logger(), self.robot, q, c.moving_fallback
                                if self.scene.has_moving() else c.fallback)
            self.q, self.q_time = q, now
            # Age of the measurement when it arrived (stamp vs. this clock),
            # for the state prediction; 0 for unstamped or implausible stamps.
            lag = (self.get_clock().now().nanoseconds - stamp) * 1e-9
            self.q_lag = lag if 0.0 < lag < self.timeout else 0.0
            self.errors.pop('state', None)
        except Exception as exc:  # never crash on input
            self.q_time = self.q_time or time.monotonic()
            self._refuse('state', exc)

    def on_command(self, msg: Float64MultiArray) -> None:
        try:
            self.u_nom = cv.command_vector(msg, self.robot.n, names=self.robot.joint_names,
                                           bound=self.max_nominal * self.robot.velocity,
                                           factor=self.max_nominal)
            self.u_time, self.u_traj = time.monotonic(), None
            self.errors.pop('command', None)
        except Exception as exc:
            self.u_time = self.u_time or time.monotonic()
            self._refuse('command', exc)

    def on_trajectory(self, msg: JointTrajectory) -> None:
        """A nominal trajectory (joint_trajectory_controller semantics: from
        ``header.stamp``, zero = on arrival; at rest after its last point).
        Every point's velocities must pass the plausibility bound."""
        try:
            start, times, pos, vel = trajectory_arrays(msg, self.robot.joint_names,
                                                       'nominal trajectory')
            for row in vel:
                cv.check_plausible(row, self.max_nominal * self.robot.velocity,
                                   self.robot.joint_names, self.max_nominal,
                                   'nominal trajectory')
            self.u_traj = (start or self.get_clock().now().nanoseconds, times, pos, vel)
            self.u_nom = self.nominal_at(self.get_clock().now().nanoseconds)
            self.u_time = time.monotonic()
            self.errors.pop('command', None)
        except Exception as exc:
            self.u_time = self.u_time or time.monotonic()
            self._refuse('command', exc)

    def nominal_at(self, stamp_ns: int) -> np.ndarray:
        """The nominal trajectory's velocity at ``stamp_ns`` (ROS clock)."""
        start, times, pos, vel = self.u_traj
        return hermite_sample(times, pos, vel, (stamp_ns - start) * 1e-9)[1]

    def on_obstacles_raw(self, data: bytes) -> None:
        """Count the markers before paying for deserialization (~0.1 ms each):
        no valid update needs more than max_obstacles deletes, one DELETEALL
        and max_obstacles adds."""
        n = cv.cdr_sequence_length(data)
        if n is not None and n > 2 * self.max_obstacles + 1:
            return self._refuse('obstacles', cv.InputError(
                f'obstacles: a MarkerArray of {n} markers is more than 2 x max_obstacles '
                f'{self.max_obstacles} + 1; refused as a whole, unread (the obstacles stay '
                'as they were)'))
        try:
            msg = deserialize_message(data, MarkerArray)
        except Exception as exc:
            return self._refuse('obstacles', exc)
        self.on_obstacles(msg)

    def on_obstacles(self, msg: MarkerArray) -> None:
        try:
            new, refused = cv.apply_markers(msg.markers, self.scene.frame, self.markers,
                                            self.max_obstacles)
        except Exception as exc:
            return self._refuse('obstacles', exc)
        self.errors.pop('obstacles', None)
        for key in [k for k in self.errors if k.startswith('marker ')]:
            del self.errors[key]
        self.errors.update(('marker ' + k, why) for k, why in new.refused.items())
        if refused:
            more = f' (and {len(refused) - 1} more markers)' if len(refused) > 1 else ''
            self.warn.warn('marker ' + refused[0], f'refused: {new.refused[refused[0]]}{more}; '
                           'commanding zero velocity until valid input')
        self.markers = new  # one scene rebuild per MarkerArray, not per marker
        self.scene = dataclasses.replace(self.scene, obstacles=list(new.obstacles.values()),
                                         version=self.scene.version + 1)
        try:
            self.filter.set_scene(self.scene)
            self.errors.pop('scene', None)
        except Exception as exc:
            self._refuse('scene', exc)

    def runtime_values(self, config: FilterConfig, timeout: float) -> dict:
        """The run-time parameters' values; ``samples`` as the count used
        (0 stands for the count from risk)."""
        values = {k: getattr(config, k) for k in _RUNTIME if k != 'command_timeout'}
        return dict(values, samples=config.sample_count(), command_timeout=timeout)

    def on_set(self, params) -> SetParametersResult:
        """Run-time changes: valid, and stricter than the values now (each
        parameter's ``stricter``) unless allow_runtime_relaxation; passthrough
        only with allow_passthrough."""
        changes, reason = dynamic_changes(PARAMS, params)
        timeout = changes.pop('command_timeout', self.timeout)
        config = self.filter.config
        old, new, looser = self.runtime_values(config, self.timeout), None, []
        try:
            new_config = dataclasses.replace(config, **changes).validate()
            new = self.runtime_values(new_config, timeout)
        except ValueError as exc:
            reason = reason or f'parameter {exc}'
        if reason is None:
            looser = [why for k in _RUNTIME if (why := loosens(_SPECS[k], old[k], new[k]))]
            to_passthrough = new['method'] == 'passthrough' and old['method'] != 'passthrough'
            if to_passthrough and not self.allow_passthrough:
                reason = ("parameter 'method': passthrough does not filter; it needs the "
                          'start-up flag allow_passthrough:=true')
            elif looser and not self.allow_relaxation:
                reason = ('; '.join(looser) + ': a run-time change may only make the filter '
                          'stricter (start-up flag allow_runtime_relaxation:=true allows it)')
        if reason:
            self.warn.warn(f'parameters {_kind(reason)}', f'parameter change refused: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        if changes:
            self.filter.update_config(**changes)
        self.timeout = self.gate.timeout = timeout
        parts = [f'{k} {value_text(getattr(config, k))} -> {value_text(v)}'
                 for k, v in changes.items() if getattr(config, k) != v]
        if timeout != old['command_timeout']:
            parts.append(f'command_timeout {old["command_timeout"]:g} -> {timeout:g}')
        if old['samples'] != new['samples'] and new_config.samples == 0:
            parts.append(f'samples (from risk) {old["samples"]} -> {new["samples"]}')
        text = ', '.join(parts)
        if not text:
            return SetParametersResult(successful=True)
        kind = 'LOOSER, allowed by allow_runtime_relaxation' if looser else 'stricter'
        self.runtime_changes.append(f'{text} ({kind}, at {time.monotonic() - self.t0:.1f} s)')
        if looser:
            self.integrity['relaxed'] = (f'loosened at run time ({len(self.runtime_changes)} '
                                         f'changes so far): {"; ".join(looser)}')
        if new['method'] == 'passthrough':
            self.integrity['passthrough'] = 'switched to passthrough (unfiltered) at run time'
        self.get_logger().warning(f'parameters changed at run time: {text} ({kind})')
        self._diag_state = None  # publish at once
        return SetParametersResult(successful=True)

    # -------------------------------------------------------------------- tick
    def tick(self) -> None:
        if self.pub_cmd.stopped:  # on the way out: zero was the last command
            return
        if self.q_time is None or self.u_time is None:
            return self.publish_diagnostics(None, 'waiting for joint_states and '
                                            '~/nominal_command')
        start, stamp_ns = time.perf_counter(), self.get_clock().now().nanoseconds
        now, n = time.monotonic(), self.robot.n
        reason, res, self.tick_inputs = None, None, (math.nan, math.nan)
        u_prev = self.filter.last_command
        if self.errors:
            self.state, reason = 'invalid', next(iter(self.errors.values()))
        elif now - self.u_time > self.timeout or now - self.q_time > self.timeout:
            which, age = max(('nominal command', now - self.u_time),
                             ('joint state', now - self.q_time), key=lambda x: x[1])
            if which == 'joint state' and self.q_repeat > self.q_time:
                which = 'joint state is frozen (header stamp not advancing): last new one'
            self.state = 'stale'
            reason = f'{which} is {age * 1e3:.0f} ms old (command_timeout {self.timeout * 1e3:g} ms)'
        else:
            try:
                if self.u_traj is not None:
                    self.u_nom = self.nominal_at(stamp_ns)
                self.tick_inputs = (now - self.q_time + self.q_lag, self.filter.horizon)
                res = self.filter.step(self.q, self.u_nom, now - self.t0, *self.tick_inputs,
                                       deadline=start + self.budget)
                self.state, reason = res.path, res.reason
            except Exception as exc:  # the control path must not die
                self.filter.fallbacks += 1
                self.state, reason = 'fallback', f'filter error: {type(exc).__name__}: {exc}'
        u = res.u if res is not None else np.zeros(n)
        vmax = self.robot.velocity * self.filter.config.velocity_scale
        u = np.clip(u, -vmax, vmax) if np.all(np.isfinite(u)) else np.zeros(n)
        self.filter.record_command(u)  # what the arm executes until the next tick
        self.publish_command(u, res.q_used if res is not None else self.q, stamp_ns)
        self.run_record.tick(cv.STATE_CODES[self.state], now - self.t0, *self.tick_inputs, self.q,
                             self.u_nom, u_prev, res, u)
        if res is not None and math.isfinite(res.h):
            self.min_h = min(self.min_h, res.h)
        self.last = res
        self.log_state(reason)
        self.check_overrun(now)
        self.pub_status.publish(cv.float_array(self.status(now, res, u), cv.STATUS_FIELDS))
        self.publish_diagnostics(res, reason)

    def log_state(self, reason: str) -> None:
        """WARN with the reason, throttled per kind of reason: every change
        between filtering (fast/constructed) and the other states, and every
        fallback or stale tick. Entering ``invalid`` was logged by the
        refusal itself."""
        group = 'filtering' if self.state in ('fast', 'constructed') else self.state
        prev, self._group = getattr(self, '_group', 'waiting'), group
        if group != prev and group != 'invalid':
            self.warn.warn(f'{prev} -> {group}: {_kind(reason)}',
                           f'state {prev} -> {self.state}: {reason}')
        elif group == prev and group in ('fallback', 'stale'):
            self.warn.warn(f'{group}: {_kind(reason)}', f'state {group}: {reason}')

    def publish_command(self, u: np.ndarray, q, stamp_ns: int) -> None:
        """``u`` valid for ``command_validity`` from the tick's start
        (``stamp_ns``, ROS clock): as a velocity array with its expiry, and as
        a trajectory from ``q`` that is at rest by then."""
        expiry = stamp_ns + int(round(self.profile.validity * 1e9))
        self.pub_cmd.publish(velocity_command(u, expiry))
        if self.pub_traj is not None and q is not None and not self.pub_cmd.stopped:
            self.pub_traj.publish(trajectory_command(self.robot.joint_names, q, u, stamp_ns,
                                                     self.profile))

    def check_overrun(self, start: float) -> None:
        """Count a tick that took longer than its period, or that started more
        than two periods after the previous one (the executor was blocked)."""
        took, prev = time.monotonic() - start, getattr(self, '_tick_start', start)
        late, self._tick_start = start - prev, start
        self.overrun = ''
        if took > self.period:
            self.overrun = f'tick overran its period: took {took * 1e3:.1f} ms'
        elif late > 2 * self.period:
            self.overrun = f'tick overran its period: started {late * 1e3:.1f} ms after the last'
        if self.overrun:
            self.overruns += 1
            self.last_overrun_ms = max(took, late) * 1e3
            self.overrun += f' (period {self.period * 1e3:g} ms, {self.overruns} overruns)'

    def status(self, now: float, res, u) -> list[float]:
        nan, t = math.nan, (res.times if res is not None else {})
        corr = float(np.linalg.norm(u - self.u_nom)) if self.u_nom is not None else nan
        vals = (res.h, res.barrier_value, res.min_sample_h, res.samples, res.support,
                res.risk_bound) if res is not None else (nan,) * 6
        return [cv.STATE_CODES[self.state], now - self.t0, *vals, t.get('total', nan),
                t.get('sampling', nan), t.get('construction', nan), t.get('qp', nan),
                self.filter.fallbacks, corr, res.end_h if res is not None else nan,
                *self.tick_inputs, self.filter.deadlines]

    def waiting(self, reason: str, error: bool) -> None:
        """Diagnostics before the robot is known (topic route)."""
        self.pub_diag.publish(cv.diagnostics(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: safety filter',
            2 if error else _LEVEL['waiting'], f'waiting: {reason}',
            {'state': 'waiting', 'reason': reason}))

    def publish_diagnostics(self, res, reason: str) -> None:
        now = time.monotonic()
        changed = getattr(self, '_diag_state', None) != self.state
        if not changed and now < self.next_diag:
            return
        self._diag_state, self.next_diag = self.state, now + self.diag_period
        values = {'state': self.state, 'reason': reason, 'method': self.filter.config.method,
                  'fallbacks': self.filter.fallbacks, 'deadlines': self.filter.deadlines,
                  'min_h_m': self.min_h,
                  'obstacles': len(self.scene), 'overruns': self.overruns,
                  'last_overrun_ms': self.last_overrun_ms,
                  'runtime_changes': '; '.join(self.runtime_changes[-20:]) or 'none',
                  'runtime_change_count': len(self.runtime_changes)}
        if res is not None:
            values.update(tick_ms=res.times.get('total', math.nan), h_m=res.h,
                          barrier_value_m=res.barrier_value, samples=res.samples,
                          support=res.support, risk_bound=res.risk_bound)
        self.pub_diag.publish(cv.diagnostics(self.get_clock().now().to_msg(),
                                             f'{self.get_fully_qualified_name()}: safety filter',
                                             max(_LEVEL[self.state], 1 if self.integrity else 0),
                                             f'{self.state}: {reason}'
                                             + (f'; {self.overrun}' if self.overrun else '')
                                             + ''.join(f'; {v}' for v in self.integrity.values()),
                                             values))

    def publish_markers(self) -> None:
        closest = self.last.closest if self.last is not None else None
        self.pub_markers.publish(cv.scene_markers(
            self.scene.obstacles, time.monotonic() - self.t0, self.scene.frame,
            self.get_clock().now().to_msg(), closest))


def main(args=None) -> int:
    return run(FilterNode, 'filter_node', args)


if __name__ == '__main__':
    raise SystemExit(main())
