"""``SafetyFilter.step(q, u_nom, t)``: the whole tick, free of ROS.

Per tick: validate the inputs, place moving obstacles at time ``t``, compute
every pair's distance at ``q``, bound the command by the velocity box and the
joint-limit barriers, run the configured method, and apply the fallback when
the method cannot produce a command. The result always carries a finite
command within the limits, and says which path produced it and why.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from .arm_motion import ArmMotion
from .arm_track import ArmTrack
from .contact import worsens_penetration
from .command import CommandPlan, ValidityProfile
from ..methods.config import FILTER_CHECKS, FilterConfig
from ..distance.model import DistanceModel, DistanceReport
from ..distance.pair import obstacle_geometries
from .deadline import lipschitz_scaled
from ..robot.limits import AccelerationLimits
from ..methods.api import FilterResult, Method, MethodOutput, StepCertifier, TickInput
from ..methods.registry import METHOD_CLASSES, LinearizedSDF
from ..methods.qp import joint_bounds
from ..robot.model import Robot
from ..methods.sampling import reachable_radius
from ..obstacles.scene import Scene

#: (FilterConfig and its checks live in .config; imported from here too.)
__all__ = ["FILTER_CHECKS", "FilterConfig", "SafetyFilter", "obstacle_geometries"]

if TYPE_CHECKING:
    from ..distance.cloud_monitor import CloudSnapshot
    from ..methods.barrier import QuadraticBarrier


class SafetyFilter:
    """The filter core shared by the ROS node, the benchmark and the CLI."""

    def __init__(self, robot: Robot, scene: Scene | None = None, config: FilterConfig | None = None) -> None:
        self.robot = robot
        self.config = (config or FilterConfig()).validate()
        self.distance = DistanceModel(robot)
        self.fallbacks = 0
        self.deadlines = 0
        self.kept = 0  # constructed ticks that kept the previous barrier (reuse_barrier)
        self.cloud: CloudSnapshot | None = None  # in use (set_cloud)
        self.cloud_speed = 0.0
        self.motion = ArmMotion(robot, self.config)
        self.set_scene(scene)
        self._build_method()

    # ------------------------------------------------------------- set-up
    def set_scene(self, scene: Scene | None) -> None:
        """Use a new or changed obstacle set (rebuilds the pair structure)."""
        self.scene = scene
        self._scene_version = scene.version if scene is not None else -1
        self._moving = bool(scene is not None and scene.has_moving())
        self.distance.set_obstacles(obstacle_geometries(scene, 0.0))
        self._apply_offsets()

    def set_cloud(self, snapshot: "CloudSnapshot | None", max_obstacle_speed: float = 0.0) -> None:
        """Include a depth cloud in every tick's clearance, or remove it.

        With a snapshot, ``h(q) = min(primitive pairs, cloud bodies)``: one pair
        per moving body, ``d_b(q) − v·(age + T)`` (``age = t − snapshot.stamp``
        at the tick's time ``t``, ``T`` the tick's horizon, ``v =
        max_obstacle_speed``), pruned like the primitive pairs, in every path
        that uses distances (sampled method, linearised method, recovery,
        deadline command, report). See :mod:`..distance.cloud`.

        Args:
            snapshot: a :class:`~..distance.cloud_monitor.CloudSnapshot` whose clearance is a
                ``KDTreeClearance`` over ``arm_bodies_for(self.robot)``; None
                removes the cloud (the ticks are then bit for bit those
                without one).
            max_obstacle_speed: how fast what the cloud shows may move (m/s);
                with a speed > 0 the fallback is the moving one
                (``moving_fallback``: a stopped arm can be walked into).

        Raises:
            ValueError: a bad speed, another robot's bodies, a field representation.
        """
        from ..distance.cloud_pairs import CloudPairs
        v = max_obstacle_speed
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
            raise ValueError(f"max_obstacle_speed: must be a finite number >= 0, got {v!r}")
        if snapshot is None:
            self.cloud, self.cloud_speed = None, 0.0
            self.distance.set_cloud(None)
            return
        pairs = snapshot.pairs
        if pairs is None or pairs.robot is not self.robot:  # (built with the snapshot: off the tick)
            pairs = CloudPairs(self.robot, snapshot.clearance)
        self.distance.set_cloud(pairs)
        self.cloud, self.cloud_speed = snapshot, float(v)
        self._apply_offsets()  # (the pair set may have grown by the cloud's bodies)

    def cloud_margin(self, t: float, horizon: float | None = None) -> float:
        """The clearance kept against the cloud's points at tick time ``t`` (m)::

            v · (age + T + moving_clearance_time) + hidden_within

        ``age = t − stamp``, ``T`` the horizon. What the cloud shows may have
        moved by ``v·age`` since its stamp and moves ``v·T`` while the command
        acts; ``moving_clearance_time`` is the reaction time moving
        primitives get too (a stopped arm can be walked into). ``hidden_within``:
        the self-filter's reach (:class:`~..distance.cloud_monitor.CloudSnapshot`): an
        obstacle kept farther than that is never removed as the arm's."""
        if (s := self.cloud) is None:
            return 0.0
        T = self.horizon if horizon is None else horizon
        return s.margin(t, self.cloud_speed, T + self.config.moving_clearance_time) \
            + s.hidden_within

    @property
    def _reacts_to_motion(self) -> bool:
        """Known moving obstacles, or a cloud whose contents may move."""
        return self._moving or (self.cloud is not None and self.cloud_speed > 0)

    def _apply_offsets(self) -> None:
        """Each moving obstacle's pairs keep, on top of the margin, the
        distance it can travel in the tick plus ``moving_clearance_time``:
        the arm then has that long to get out of the way of an obstacle that
        keeps coming (a stopped arm or a one-tick margin is run into)."""
        c, dm = self.config, self.distance
        speed = ({o.name: o.max_speed() for o in self.scene.obstacles}
                 if self._moving and self.scene is not None else {})
        reach = c.moving_clearance_time + c.dt * c.latency_factor
        dm.set_pair_offsets(np.array([speed.get(p.name_b, 0.0) * reach if p.kind == "obstacle"
                                      else 0.0 for p in dm.pairs]))
        self.lag_gain = self.motion.lag_gain(dm)

    @property
    def limits(self) -> AccelerationLimits:
        """The acceleration (and jerk) limits the filter was told (``config``)."""
        return self.motion.limits

    @property
    def accounts_stop(self) -> bool:
        """:attr:`~.arm_motion.ArmMotion.accounts_stop`."""
        return self.motion.accounts_stop

    def update_config(self, **changes: Any) -> None:
        """Change parameters (validated; effective from the next tick)."""
        names = {f.name for f in fields(FilterConfig)}
        unknown = [k for k in changes if k not in names]
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown filter parameter")
        new = replace(self.config, **changes).validate()
        motion = ArmMotion(self.robot, new)  # (a count that does not fit the robot: refused)
        self.config, self.motion = new, motion
        self._build_method()

    def _build_method(self) -> None:
        c = self.config
        self.samples = c.sample_count()
        self.method: Method = METHOD_CLASSES[c.method].from_config(self.distance, c, self.samples)
        # Zero velocity is safe only while nothing moves (a stopped arm can be hit):
        # then the fallback first tries a linearised-SDF step away (moving_fallback).
        self.recovery = LinearizedSDF(self.distance, c.recovery_gain, c.activation_distance,
                                      soft=True)
        # A tick out of time may slide along the walls with a linearised step (certified).
        self.linear_step = LinearizedSDF(self.distance, c.kappa, c.activation_distance)
        self.vmax = self.robot.velocity * c.velocity_scale
        # The ball and the QP's step use the horizon a command may act for.
        self.horizon = c.horizon
        self.radius = reachable_radius(self.vmax, self.horizon)
        self.track = ArmTrack(self.motion, self.horizon)  # the commands sent, the rate box
        self._apply_offsets()  # (they depend on dt and moving_clearance_time)

    # ---------------------------------------------------- the command's motion
    def velocity_expiry(self, u: np.ndarray, horizon: float | None = None) -> float:
        """``T`` (s after the command's start): the expiry velocity command
        ``u`` carries (:meth:`~.arm_motion.ArmMotion.velocity_expiry`);
        ``horizon``: the tick's ``T`` when the caller gave one to :meth:`step`
        (default :attr:`command_horizon`)."""
        return self.motion.velocity_expiry(self.command_horizon if horizon is None else horizon)

    @property
    def command_horizon(self) -> float:
        """``T`` of the routes: ``command_validity`` when set, else the
        filter's horizon (never more than what a tick verifies)."""
        c = self.config
        return c.command_validity if c.command_validity > 0 else self.horizon

    def validity_profile(self, u: np.ndarray, horizon: float | None = None) -> ValidityProfile:
        """The trajectory the trajectory route sends for command ``u``
        (:meth:`~.arm_motion.ArmMotion.profile`), held for ``T =``
        :meth:`velocity_expiry`: exactly ``ValidityProfile(T, period)``
        without limits."""
        return self.motion.profile(u, self.velocity_expiry(u, horizon))

    # --------------------------------------------------------------- tick
    def zero(self, reason: str, h: float = math.nan) -> FilterResult:
        """The command that is safe by construction for the kinematic model."""
        return FilterResult(u=np.zeros(self.robot.n), path="fallback", reason=reason, h=h,
                            fallbacks=self.fallbacks)

    def stop(self, reason: str, h: float = math.nan) -> FilterResult:
        """The fallback command: zero without acceleration limits; with them
        one period of the synchronised stop from the velocity the arm executes
        (:meth:`~.arm_motion.ArmMotion.brake`), which stays on the segment the
        previous tick verified (static obstacles; moving ones: the margins kept
        for their travel until the stop)."""
        if not self.limits.limited:
            return self.zero(reason, h)
        u = self.motion.brake(self.track.v_ref, self.vmax)
        return FilterResult(u=u, path="fallback", h=h, fallbacks=self.fallbacks,
                            reason=f"{reason}; braking at the acceleration limits along the "
                                   f"verified path")

    def step(self, q: np.ndarray, u_nom: np.ndarray, t: float = 0.0, q_age: float = 0.0,
             horizon: float | None = None, deadline: float | None = None,
             v_arm: np.ndarray | None = None) -> FilterResult:
        """One tick.

        Args:
            q: measured joint positions (rad).
            u_nom: nominal joint velocities (rad/s).
            t: the tick's time (s): keys the sampler and places moving obstacles.
            q_age: how old ``q`` is (s); with ``predict_state`` the filter works
                on ``q + u_last·min(q_age, T)`` (the arm kept executing the last
                command, for no longer than it was valid).
            horizon: how long this command may act (s), when the caller knows
                better than ``config.horizon``; the larger wins (at most 10×).
            deadline: ``time.perf_counter()`` value by which the tick must have
                its answer; None = ``tick_budget`` × the period from now (no
                deadline when the budget is 0). Past it, the method is cut
                short and the tick answers with :meth:`deadline_command`.
                ``-inf`` takes that answer at once (a replay of such a tick).
            v_arm: the velocities measured with ``q`` (rad/s, joint_states);
                None (or not finite): the last command (:attr:`last_command`).
                With limits the command stays within ``a·dt`` of the arm's
                velocity (the rate box), and the fallback brakes from it.

        Returns:
            The tick's :class:`FilterResult`: a finite command within the
            velocity (and acceleration) limits, proven for ``q + u·s``, ``s ∈
            [0, travel]`` (:func:`~.command.verified_travel`), ``margin`` +
            the lag of its rate box clear (:meth:`~.arm_motion.ArmMotion.rate_fraction`).
        """
        t0 = time.perf_counter()
        self.track.begin(t, v_arm, q_age)
        if deadline is None:
            deadline = t0 + self.config.budget
        res = self._step(q, u_nom, t, q_age, t0, horizon, deadline, v_arm)
        self.track.end(res.u)
        return res

    @property
    def last_command(self) -> np.ndarray:
        """The command the next tick's state prediction starts from."""
        return self.track.u_last

    @property
    def plan(self) -> CommandPlan | None:
        """The trajectory route's sent commands (:attr:`~.arm_track.ArmTrack.plan`)."""
        return self.track.plan

    def count_fallback(self) -> None:
        """Count a tick that answered with a fallback (``fallbacks``): the
        filter's own, or a caller's whose call to :meth:`step` failed."""
        self.fallbacks += 1

    def offer_barrier(self, barrier: QuadraticBarrier | None) -> None:
        """The barrier the next :meth:`step` may keep (``reuse_barrier``): a
        replay gives each tick the one it kept (``FilterResult.kept_from``), or None."""
        keeper = getattr(self.method, "keeper", None)
        if keeper is not None:
            keeper.last = barrier

    def record_command(self, u: np.ndarray, t: float | None = None, repeat: bool = False) -> None:
        """The command actually sent (e.g. zeros on a stale tick); the state
        prediction of the next tick uses it.

        Args:
            u: the velocity sent (rad/s).
            t: the tick's time (s, step's ``t``) when ``u`` was sent as a
                trajectory stamped ``t + start_delay`` (the trajectory route):
                it joins the plan (:class:`~.command.CommandPlan`) the next
                ticks predict from. None: a velocity command (``q + u·age``).
            repeat: ``u`` is the command sent before, given again to seed a
                tick replayed on its own (equal to it: nothing changes).
        """
        self.track.record(u, t, self.validity_profile(u).hold, repeat)

    def predict(self, q: np.ndarray, t: float, q_age: float,
                v_arm: np.ndarray | None = None) -> np.ndarray:
        """The state the tick's command starts from (with ``predict_state``).

        With a plan (trajectory route): the measured state plus what the
        sent trajectories move the arm by from its stamp to the command's
        start ``t + D``, ``q + ∫ v`` over ``[t − q_age, t + D]``
        (:meth:`~.command.CommandPlan.predict`).
        Without: ``q + u_last·min(q_age, T)`` (the arm kept executing the
        last velocity command, for no longer than it was valid); with
        acceleration limits and a measured ``v_arm``, the lagging arm's way
        from ``v_arm`` toward ``u_last`` (:meth:`~.arm_motion.ArmMotion.since_measurement`).

        Args:
            q: measured joint positions (rad), ``q_age`` s old at ``t``.
            t: the tick's time (s).
            q_age: the measurement's age (s); nan: no prediction.
            v_arm: the velocities measured with ``q`` (None: not measured).
        Returns:
            the joint positions (n,) the command is verified from.
        """
        return self.track.predict(q, t, q_age, v_arm)

    def _step(self, q, u_nom, t: float, q_age: float, t0: float, horizon: float | None,
              deadline: float, v_arm: np.ndarray | None = None) -> FilterResult:
        n = self.robot.n
        q = np.asarray(q, dtype=float).reshape(-1)
        u_nom = np.asarray(u_nom, dtype=float).reshape(-1)
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            self.count_fallback()
            return self.stop(f"invalid joint positions (need {n} finite values)")
        if u_nom.shape != (n,) or not np.all(np.isfinite(u_nom)):
            self.count_fallback()
            return self.stop(f"invalid nominal command (need {n} finite values)")
        q = self.predict(q, t, q_age, v_arm)
        if self.scene is not None and self.scene.version != self._scene_version:
            self.set_scene(self.scene)
        T = self.horizon
        if horizon is not None and math.isfinite(horizon) and horizon > T:
            T = min(horizon, 10.0 * self.horizon)
        d_now, closest = np.array([]), None
        try:
            S, duration = self._tick_travel(q, T)
            d_now, closest, d_center = self._tick_distances(q, t, duration)
            S = self._narrow(q, T, S, d_center)
            out = self._filter_tick(q, u_nom, t, S, d_center, deadline)
        except Exception as exc:  # never let numerical trouble escape the control path
            out = MethodOutput(None, "failed", f"error: {type(exc).__name__}: {' '.join(str(exc).split())}")
            d_now, S = np.array([]), math.nan
        return self._result(out, q, u_nom, T, d_now, closest, t0, S)

    def _narrow(self, q: np.ndarray, T: float, S: float, d_center: np.ndarray) -> float:
        """Narrow the rate box so the lag stays a share of the clearance
        beyond the margin (:meth:`~.arm_track.ArmTrack.narrow`), and return
        the segment ``S`` of the narrowed box: shorter (its corner is
        slower), except with moving obstacles, whose places were taken at
        the whole box's end."""
        if not self.limits.limited:
            return S
        self.track.narrow(self.lag_gain, float(d_center.min()) - self.config.margin
                          if d_center.size else math.inf)
        if self.track.rate >= 1.0 or self._reacts_to_motion:
            return S
        return self._tick_travel(q, T)[0]

    def _tick_travel(self, q: np.ndarray, T: float) -> tuple[float, float]:
        """:meth:`~.arm_motion.ArmMotion.tick_travel` of the whole box; ``(T, T)`` without."""
        if not self.accounts_stop:
            return T, T
        return self.motion.tick_travel(*self._bounds(q, self.vmax), T)

    def _tick_distances(self, q: np.ndarray, t: float, T: float
                        ) -> tuple[np.ndarray, DistanceReport | None, np.ndarray]:
        """The pair distances at ``q``: raw at ``t`` (what the tick reports,
        with its nearest points) and, less the pair offsets, those the method
        keeps (moving obstacles: where they will be at ``t + T``)."""
        if self.cloud is not None:
            self.distance.set_cloud_margin(self.cloud_margin(t, T + self.config.start_delay))
        if self._moving and self.scene is not None:
            self.distance.update_placements([o.se3_at(t) for o in self.scene.obstacles])
        d_now = self.distance.pair_distances(q, raw=True)
        # Read the nearest points now: the sampling reuses the same results.
        closest = self.distance.pair_report(q, int(np.argmin(d_now)), float(np.min(d_now))) \
            if d_now.size else None
        d_center = d_now - self.distance.offset
        if self._moving and self.scene is not None:
            # Known motion: the command must be safe against where the
            # obstacles will be when it has acted, so the SDF is sampled
            # at t + D + T (D: start_delay). (At t alone the arm only keeps its distance from
            # the obstacles' current places and an approaching ball walks
            # into it by speed·dt every tick.) The margin below still
            # covers the motion within the tick.
            # (A command starts acting by start_delay after t.)
            t_end = t + self.config.start_delay + T
            self.distance.update_placements(
                [o.se3_at(t_end) for o in self.scene.obstacles])
            d_center = self.distance.pair_distances(q)  # less the pair offsets
        return d_now, closest, d_center

    def _input_set(self, q: np.ndarray, u_nom: np.ndarray, d_center: np.ndarray, T: float
                   ) -> tuple[float, np.ndarray, np.ndarray, float]:
        """The tick's input set: the velocity box scaled by ``s``, as
        ``(s, lo, hi, r)`` with ``r`` the reachable-ball radius over ``T``."""
        c = self.config
        # A slow nominal needs only a small reachable ball, and the same N
        # samples then resolve millimetre gaps (the ball's radius scales with s).
        scale = 1.0
        inside = self._reacts_to_motion and bool(d_center.size) and \
            float(d_center.min()) < c.margin
        # Inside the margin of a moving obstacle the state may have to get
        # out faster than the nominal moves: the whole box then.
        if c.method == "sampled_cbf" and c.min_ball_scale < 1.0 and not inside:
            scale = float(np.clip(c.ball_headroom * np.max(np.abs(u_nom) / self.vmax),
                                  c.min_ball_scale, 1.0))
            if c.step_per_clearance > 0 and d_center.size:
                # Near an obstacle also bound how far any body can move in
                # the tick by the clearance: the samples get finer where
                # the gap is small (no body moves more than the bound).
                step = c.step_per_clearance * max(float(d_center.min()), 0.0) + c.min_step
                full = self.radius * float(self.distance.lipschitz.max())
                scale = float(np.clip(min(scale, step / full), 0.02, 1.0))
        vmax = self.vmax * scale
        lo, hi = self._bounds(q, vmax)
        if self.accounts_stop:  # the box itself (rate box, braking speeds) over S
            radius = max(float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi)))) * T,
                         1e-6 * self.radius)
        else:
            radius = self.radius if (scale == 1.0 and T == self.horizon) \
                else reachable_radius(vmax, T)
        return scale, lo, hi, radius

    def _filter_tick(self, q: np.ndarray, u_nom: np.ndarray, t: float, T: float,
                     d_center: np.ndarray, deadline: float) -> MethodOutput:
        """The method's answer (or the deadline command), vetted, and the
        recovery step when it has none and the fallback mode asks for one."""
        c, track = self.config, self.track
        # (moving obstacles: their travel is in the pair offsets; a lagging arm's
        # distance from the segment: the lag of the rate box, _narrow)
        scale, lo, hi, radius = self._input_set(q, u_nom, d_center, T)
        lag = self.motion.lag_of(self.distance, track.widths, track.w_prev)
        if d_center.size and float(d_center.min()) < c.margin:
            # Inside the margin the tick only has to get out (its box whole:
            # ArmMotion.rate_fraction); asking for the lag on top would put
            # the clear side beyond the ball of an arm at rest.
            lag = 0.0
        margin = c.margin + lag if lag else c.margin
        tick = TickInput(q, u_nom, lo, hi, T, radius, margin, d_center, t, deadline)
        out = MethodOutput(None, "deadline") if time.perf_counter() >= deadline \
            else self.method.compute(track.method_tick(tick))
        if out.path == "deadline":
            out = dataclasses.replace(self._deadline_answer(tick), times=out.times)
        if out.u is not None and c.method != "passthrough":
            why = worsens_penetration(self.distance, q, out.u, d_center)
            if why:
                out = MethodOutput(None, "failed", why)
        mode = c.moving_fallback if self._reacts_to_motion else c.fallback
        # (not gated by the clock: one small QP, and a tick's answer must not
        # depend on how fast it ran, or refilter --check could not repeat it)
        if out.u is None and mode == "recover":
            if scale < 1.0:  # the step away may use the whole velocity box
                tick.lo, tick.hi = self._bounds(q, self.vmax)
            rec = self.recovery.compute(tick)
            if rec.u is not None:
                rec.reason = f"recovery after {out.reason}"
                rec.path = "fallback"
                out = rec
        return out

    def _result(self, out: MethodOutput, q: np.ndarray, u_nom: np.ndarray, T: float,
                d_now: np.ndarray, closest: DistanceReport | None, t0: float,
                S: float = math.nan) -> FilterResult:
        """The tick's record: the command (:meth:`stop` when the method has
        none, or one the arm cannot execute), the counts, the clearance at
        ``q`` and the total time since ``t0``."""
        h = math.inf if self.distance.pairs == [] else math.nan
        if d_now.size:
            h = float(np.min(d_now))
        else:
            closest = None
        if out.u is not None and self.limits.limited and np.all(np.isfinite(out.u)):
            out = self.motion.executable(out, self.track.v_ref, self.track.widths)
        if out.u is None or not np.all(np.isfinite(out.u)):
            self.count_fallback()
            res = self.stop(out.reason or "method failed", h)
            path, u, out.reason = "fallback", res.u, res.reason
        else:
            u = np.clip(out.u, -self.vmax, self.vmax)
            path = out.path
            if path == "fallback":  # the recovery step
                self.count_fallback()
            elif path == "deadline":
                self.deadlines += 1
            elif out.kept:
                self.kept += 1
        times = dict(out.times)
        times["total"] = (time.perf_counter() - t0) * 1e3
        return FilterResult(
            u=u, path=path, reason=out.reason, h=h, barrier_value=out.barrier_value,
            min_sample_h=out.min_sample_h, samples=out.samples, support=out.support,
            risk_bound=out.risk_bound, times=times, closest=closest, fallbacks=self.fallbacks,
            kept=out.kept and path == "constructed",
            kept_from=out.kept_from if out.kept and path == "constructed" else None,
            modified=bool(not np.array_equal(u, u_nom)), barrier=out.barrier,
            end_h=out.end_h if path in ("fast", "constructed") else math.nan, q_used=q,
            deadlines=self.deadlines, horizon=T, travel=S if self.accounts_stop else T)

    def _deadline_answer(self, tick: TickInput) -> MethodOutput:
        """Out of time: the deadline command; with moving obstacles and
        ``moving_fallback: recover`` first the recovery step over the whole
        box (a stopped or slowed arm can still be hit), as a method failure
        would get. One small QP, no construction."""
        if self._reacts_to_motion and self.config.moving_fallback == "recover":
            lo, hi = self._bounds(tick.q, self.vmax)  # the step away may use the whole box
            full = dataclasses.replace(tick, lo=lo, hi=hi)
            rec = self.recovery.compute(full)
            if rec.u is not None:
                return MethodOutput(rec.u, "deadline", "out of time (tick_budget): recovery "
                                    "step (moving obstacles)")
        scaled = self.deadline_command(tick)
        assert scaled.u is not None  # (deadline_command always answers)
        if not isinstance(self.method, StepCertifier) or \
                np.array_equal(scaled.u, np.clip(tick.u_nom, tick.lo, tick.hi)):
            return scaled  # (the whole nominal is clear by the bound)
        lin = self.linear_step.compute(tick)
        if lin.u is not None:
            h_c = float(np.min(tick.d_center)) if tick.d_center.size else math.inf
            need = min(h_c, self.config.verify_fraction * tick.margin)
            h_end = self.method.certify_step(tick, lin.u)
            if h_end >= need:  # the constructed path's acceptance of a step
                return MethodOutput(lin.u, "deadline", "out of time (tick_budget): linearised "
                                    f"step, certified (end point {h_end * 1e3:.2f} mm)",
                                    end_h=h_end)
        return scaled

    def deadline_command(self, tick: TickInput) -> MethodOutput:
        """The answer of a tick out of time (``tick.horizon`` = the segment
        ``S``): the nominal scaled (from the braking step, with limits) until
        the Lipschitz bound alone proves the segment clear; within ``[tick.lo,
        tick.hi]`` (:func:`~.deadline.lipschitz_scaled`)."""
        u_b = np.clip(self.motion.brake(self.track.v_ref, self.vmax), tick.lo, tick.hi) \
            if self.limits.limited else None
        return lipschitz_scaled(self.distance, tick, u_b)

    def _bounds(self, q: np.ndarray, vmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The velocity box ``±vmax`` intersected with the position-limit
        barriers; with acceleration limits also the braking speeds and the
        rate box (:meth:`~.arm_motion.ArmMotion.executable_box`)."""
        c = self.config
        lower, upper = self.robot.lower + c.joint_limit_margin, self.robot.upper - c.joint_limit_margin
        lo, hi = joint_bounds(q, lower, upper, vmax, min(c.joint_limit_gain, c.rate_hz))
        if not self.limits.limited:
            return lo, hi
        tr = self.track
        lo, hi, tr.widths = self.motion.executable_box(q, lo, hi, lower, upper, tr.v_ref,
                                                       self.horizon, tr.rate)
        return lo, hi
