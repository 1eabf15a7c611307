"""The filter's tick and what it publishes, shared by filter_node and
filter_lifecycle_node (:class:`TickMixin`; the state it reads is set up by
:class:`cbf_filter.nodes.filter_node.FilterBase`).

One clock: every time here but the deadline is the node's ROS clock, the
clock of the tick timer (``use_sim_time``: the ``/clock`` topic). Input ages
(``command_timeout``), the ``t`` and horizon given to ``SafetyFilter.step``,
the command's stamp and expiry, overruns and the diagnostics period all read
it, so a simulation that runs slower or faster than real time, or pauses,
sees a consistent filter. Only the tick's compute deadline (``tick_budget``)
is on ``time.perf_counter``: it bounds real computation, which a simulated
clock does not measure (rclpy updates sim time between callbacks, so inside
a tick the ROS clock stands still).
"""
from __future__ import annotations

import math
import time

import numpy as np

from cbf_filter.core.filter.command import command_start
from cbf_filter.core.filter.states import STATE_CODES
from cbf_filter.nodes.diagnostics import diagnostics
from cbf_filter.nodes.markers import scene_markers
from cbf_filter.nodes.status import STATUS_FIELDS, float_array
from cbf_filter.nodes.command_msgs import (braking_trajectory, trajectory_command,
                                           velocity_command)
from cbf_filter.nodes.filter_params import LEVEL


class TickMixin:
    """``tick`` and the outputs: commands, ``~/status``, diagnostics, markers."""

    def now_s(self) -> float:
        """The node's ROS clock [s] (sim time with use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def tick(self) -> None:
        if self.out.cmd is None or self.out.cmd.stopped:  # released, or zero was the last
            return
        if self.inputs.q_time is None or self.inputs.u_time is None:
            return self.publish_diagnostics(None, 'waiting for joint_states and '
                                            '~/nominal_command')
        inp, ticks = self.inputs, self.ticks
        start, stamp_ns = time.perf_counter(), self.get_clock().now().nanoseconds
        now = stamp_ns * 1e-9
        if ticks.t0 == 0.0:  # sim time without /clock yet at start: count from here
            ticks.t0 = now
        reason, res, ticks.step_inputs = None, None, (math.nan, math.nan)
        self.cloud.used = None
        u_prev = self.filter.last_command
        if inp.errors:
            ticks.state, reason = 'invalid', next(iter(inp.errors.values()))
        elif (why := self.stale_reason(now)) is not None:
            ticks.state, reason = 'stale', why
        elif (held := self.cloud_hold(now)) is not None:
            ticks.state, reason = held
        else:
            try:
                if inp.u_traj is not None or inp.u_next is not None:
                    inp.u_nom = self.nominal_at(stamp_ns)
                self.apply_cloud()
                ticks.step_inputs = (self.state_age(now), self.filter.horizon)
                res = self.filter.step(inp.q, inp.u_nom, now - ticks.t0, *ticks.step_inputs,
                                       deadline=start + self.filter.config.budget, v_arm=inp.v_arm)
                ticks.state, reason = res.path, res.reason
            except Exception as exc:  # the control path must not die
                self.filter.count_fallback()
                ticks.state, reason = 'fallback', f'filter error: {type(exc).__name__}: {exc}'
        u = res.u if res is not None else self.held(u_prev)
        vmax = self.robot.velocity * self.filter.config.velocity_scale
        u = np.clip(u, -vmax, vmax) if np.all(np.isfinite(u)) else self.held(u_prev)
        q_cmd, start = self.command_origin(res, now), self.command_start_ns(stamp_ns)
        if (late := self.late_reason(stamp_ns, start)) is not None:
            ticks.state, reason, u = 'late', late, self.held(u_prev)
            if self.ended(u, start):  # the controller refuses it: the last one runs on
                q_cmd = None
        if self.out.traj is None or q_cmd is None:
            q_cmd = None  # no trajectory: a velocity command, not part of the plan
        # What the arm executes until the next tick (the plan the next predicts from).
        self.filter.record_command(u, None if q_cmd is None else now - ticks.t0)
        self.publish_command(u, q_cmd, start)
        self.out.record.tick(STATE_CODES[ticks.state], now - ticks.t0, *ticks.step_inputs, inp.q,
                             inp.u_nom, u_prev, res, u, cloud=self.cloud.used, q_cmd=q_cmd,
                             v_arm=inp.v_arm if res is not None else None)
        if res is not None and math.isfinite(res.h):
            ticks.min_h = min(ticks.min_h, res.h)
        ticks.last = res
        ticks.state_log.log(ticks.state, reason)
        ticks.overruns.check(now, self.now_s())  # both on the timer's (ROS) clock
        self.out.status.publish(float_array(self.status(now, res, u), STATUS_FIELDS))
        self.publish_diagnostics(res, reason)

    def held(self, last: np.ndarray) -> np.ndarray:
        """The command of a tick that does not filter (stale, invalid or late
        input, a failed step): one period of braking from ``last``, the command
        sent before (``ArmMotion.brake``: zero without acceleration limits), so
        the arm stays on its verified path; ``refilter`` repeats it."""
        return self.filter.motion.brake(last, self.filter.vmax)

    def cloud_hold(self, now: float) -> tuple[str, str] | None:
        """``(state, reason)`` when the cloud input holds the arm (no cloud
        yet: waiting; older than cloud_timeout: stale; the newest refused:
        invalid), None when the tick may filter (then ``self.cloud.snap`` is
        the one snapshot it uses; None without a cloud_topic)."""
        self.cloud.snap = None
        if self.cloud.input is None:
            return None
        state, why, snap = self.cloud.input.gate(now)
        if state != 'fresh':
            return state, f'cloud on {self.cloud.input.topic_name}: {why}'
        self.cloud.snap = snap
        return None

    def apply_cloud(self) -> None:
        """Give the filter the tick's cloud (core/distance/cloud_feed.py: the path the
        replay takes too) and note it for the tick record."""
        snap = self.cloud.snap
        if snap is None:
            return
        stamp = snap.stamp - self.ticks.t0  # on the clock of step's t
        self.cloud.feed.apply(self.filter, snap, stamp)
        self.cloud.used = (snap.stamp, stamp, snap.q)

    def state_age(self, now: float) -> float:
        """How old the joint state is at ``now`` by its stamp (s): since its
        arrival plus its delivery delay (``JointStateGate.lag``)."""
        return now - self.inputs.q_time + self.inputs.q_lag

    def stale_reason(self, now: float) -> str | None:
        """Why the inputs are too old at ``now`` (ROS clock), None if fresh: an
        input whose newest message was refused for its stamp first."""
        s, inp = self.settings, self.inputs
        if inp.stamp_faults:
            return next(iter(inp.stamp_faults.values()))
        if now - inp.u_time <= s.timeout and now - inp.q_time <= s.timeout:
            age = self.state_age(now)
            if age <= s.max_state_age:
                return None
            return (f'joint state is {age * 1e3:.0f} ms old by its stamp (max_state_age '
                    f'{s.max_state_age * 1e3:g} ms)')
        which, age = max(('nominal command', now - inp.u_time),
                         ('joint state', now - inp.q_time), key=lambda x: x[1])
        if which == 'joint state' and inp.q_repeat > inp.q_time:
            which = 'joint state is frozen (header stamp not advancing): last new one'
        return f'{which} is {age * 1e3:.0f} ms old (command_timeout {s.timeout * 1e3:g} ms)'

    def command_origin(self, res, now: float) -> np.ndarray | None:
        """The state the command starts from: the one step verified from (its
        prediction for the command's start), else the prediction of the
        measured state (a zero command held where the arm will be)."""
        if res is not None and res.q_used is not None:
            return res.q_used
        if self.inputs.q is None or self.inputs.q_time is None:
            return self.inputs.q
        return self.filter.predict(self.inputs.q, now - self.ticks.t0, self.state_age(now))

    def command_start_ns(self, stamp_ns: int) -> int:
        """When the tick's command starts (ROS clock, ns). Trajectory route:
        always ``D`` (``start_delay``) after the tick's start ``stamp_ns``:
        the controller runs the previous command until then, so the state
        there is known from the plan. Velocity route (a forward controller
        executes on arrival): the publication, at most ``D`` late
        (``command_start``)."""
        if self.out.traj is not None:
            return stamp_ns + self.settings.delay_ns
        return command_start(stamp_ns, self.get_clock().now().nanoseconds, self.settings.delay_ns)

    def late_reason(self, stamp_ns: int, start_ns: int) -> str | None:
        """Why the tick's command must be zero: a trajectory published after
        its own start (the tick ran past ``start_delay``) would be joined
        late, with the previous command's motion in the part it skips; zero
        stops the arm on the previous command's verified path. None: on time."""
        if self.out.traj is None or not self.settings.delay_ns:
            return None
        now_ns = self.get_clock().now().nanoseconds
        if now_ns <= start_ns:
            return None
        return (f'published {(now_ns - stamp_ns) * 1e-6:.1f} ms after the tick started, '
                f'past its start (start_delay {self.settings.delay_ns * 1e-6:g} ms): zero')

    def ended(self, u: np.ndarray, start: int) -> bool:
        """Whether the trajectory of ``u`` from ``start`` (ns) is over now:
        joint_trajectory_controller rejects a trajectory that ends before it
        arrives, so one this late is not sent and does not join the plan (the
        arm runs the last one on, to rest along its verified profile)."""
        end = start + int(round(self.filter.validity_profile(u).validity * 1e9))
        return end <= self.get_clock().now().nanoseconds

    def publish_command(self, u: np.ndarray, q, start: int) -> None:
        """``u`` from its start ``start`` (ns, ROS clock; :meth:`command_start_ns`),
        as the core says it travels (``core/filter/command.py`` ``verified_travel``):
        a velocity array that expires at ``start + T`` (``velocity_expiry``;
        command_watchdog brakes from then), and a trajectory from ``q``
        stamped ``start`` along ``validity_profile(u)``: held, then to rest
        within the acceleration limits; with limits it ramps in from the
        plan's velocity at ``start`` (``CommandPlan.last_ramp``)."""
        f = self.filter
        expiry = start + int(round(f.velocity_expiry(u) * 1e9))  # full speed until then
        self.out.cmd.publish(velocity_command(u, expiry))
        if self.out.traj is not None and q is not None and not self.out.cmd.stopped:
            ramp = f.plan.last_ramp() if f.plan is not None else None
            self.out.traj.publish(trajectory_command(self.robot.joint_names, q, u, start,
                                                     f.validity_profile(u), ramp))

    def publish_zero(self) -> None:
        """Stop now (on the way out, on deactivation): zero velocity on the
        array; on the trajectory output a trajectory from the predicted state
        that brings the last command to rest at the acceleration limits
        (at rest at once without limits; none before a joint state arrived).
        The process cannot ramp the array after it is gone: docs/safety.md."""
        if self.out.cmd is None or self.out.cmd.stopped:
            return
        now_ns = self.get_clock().now().nanoseconds
        self.out.cmd.publish(velocity_command(np.zeros(self.robot.n), now_ns))
        f = self.filter
        u, lim = f.last_command, f.limits
        if lim.limited and f.plan is not None and len(f.plan):
            u = f.plan.velocity(now_ns * 1e-9 - self.ticks.t0)  # (mid-ramp: from where it is)
        # at rest at the last joint state; braking from where the plan has the arm now
        q = self.command_origin(None, now_ns * 1e-9) if lim.limited else self.inputs.q
        if self.out.traj is not None and q is not None:
            tau = lim.braking_time(u) if lim.limited else 0.0
            self.out.traj.publish(braking_trajectory(self.robot.joint_names, q, u, now_ns, tau))

    def status(self, now: float, res, u) -> list[float]:
        nan, t = math.nan, (res.times if res is not None else {})
        corr = float(np.linalg.norm(u - self.inputs.u_nom)) if self.inputs.u_nom is not None else nan
        vals = (res.h, res.barrier_value, res.min_sample_h, res.samples, res.support,
                res.risk_bound) if res is not None else (nan,) * 6
        return [STATE_CODES[self.ticks.state], now - self.ticks.t0, *vals, t.get('total', nan),
                t.get('sampling', nan), t.get('construction', nan), t.get('qp', nan),
                self.filter.fallbacks, corr, res.end_h if res is not None else nan,
                *self.ticks.step_inputs, self.filter.deadlines, self.filter.kept]

    def waiting(self, reason: str, error: bool) -> None:
        """Diagnostics before the robot is known (topic route)."""
        self.pub_diag.publish(diagnostics(
            self.get_clock().now().to_msg(), f'{self.get_fully_qualified_name()}: safety filter',
            2 if error else LEVEL['waiting'], f'waiting: {reason}',
            {'state': 'waiting', 'reason': reason}))

    def publish_diagnostics(self, res, reason: str) -> None:
        now, ticks = self.now_s(), self.ticks
        if ticks.diag_state == ticks.state and now < ticks.next_diag:
            return
        ticks.diag_state, ticks.next_diag = ticks.state, now + self.settings.diag_period
        changes, integrity = self.policy.changes, self.policy.integrity
        values = {'state': ticks.state, 'reason': reason, 'method': self.filter.config.method,
                  'fallbacks': self.filter.fallbacks, 'deadlines': self.filter.deadlines,
                  'kept': self.filter.kept,
                  'min_h_m': ticks.min_h,
                  'obstacles': len(self.scene), 'overruns': ticks.overruns.count,
                  'last_overrun_ms': ticks.overruns.last_ms,
                  'runtime_changes': '; '.join(changes[-20:]) or 'none',
                  'runtime_change_count': len(changes)}
        if res is not None:
            values.update(tick_ms=res.times.get('total', math.nan), h_m=res.h,
                          barrier_value_m=res.barrier_value, samples=res.samples,
                          support=res.support, risk_bound=res.risk_bound)
        stamp = self.get_clock().now().to_msg()
        arr = diagnostics(stamp, f'{self.get_fully_qualified_name()}: safety filter',
                          max(LEVEL[ticks.state], 1 if integrity else 0),
                          f'{ticks.state}: {reason}'
                          + (f'; {ticks.overruns.text}' if ticks.overruns.text else '')
                          + ''.join(f'; {v}' for v in integrity.values()), values)
        if self.cloud.input is not None:  # its own entry: state, reason, counts, size, times
            c = self.cloud.input.values(now)
            arr.status.extend(diagnostics(
                stamp, f'{self.get_fully_qualified_name()}: cloud',
                0 if c['cloud_state'] == 'fresh' else LEVEL[c['cloud_state']],
                f"{c['cloud_state']}: {c['cloud_reason']}", c).status)
        self.pub_diag.publish(arr)

    def publish_markers(self) -> None:
        closest = self.ticks.last.closest if self.ticks.last is not None else None
        self.out.markers.publish(scene_markers(
            self.scene.obstacles, self.now_s() - self.ticks.t0, self.scene.frame,
            self.get_clock().now().to_msg(), closest))
