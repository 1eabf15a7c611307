"""Closed-loop benchmark: nominal follower → SafetyFilter → ``q̇ = u``, K trials.

Everything runs in-process with the same :class:`SafetyFilter` the ROS node
runs. Per trial:

* the start is perturbed by up to ``start_perturbation`` rad per joint
  (uniform), static obstacles by up to ``obstacle_perturbation`` m (uniform
  direction, uniform length), both from the trial's seed. Obstacles whose
  names share the prefix before their first ``_``, unless the rest is a
  number (``board_top``, ``board_left`` …; ``shelf_*``) form one rigid part and move together:
  shifting the pieces of one board independently would close the very gap
  the scene is built around; ``ball_3`` or ``block`` move on their own;
* every tick (``dt = 1/rate``) the follower gives ``u_nom``, the filter
  returns ``u``, and ``q`` is integrated exactly (``q̇ = u`` is constant over
  the tick); with ``arm_acceleration`` (rad/s² per joint) the arm lags
  instead: at 1 kHz ``v ← v + clip(u − v, ±a·h)``, ``q ← q + v·h``
  (:class:`~cbf_filter.tools.lagging_arm.LaggingArm`), and the filter is
  given ``v`` as the executed velocity;
* the peak commanded acceleration ``max |u_k − u_{k−1}|/dt`` and jerk
  ``max |u_k − 2u_{k−1} + u_{k−2}|/dt²`` (the arm starts at rest), per joint
  and over the trial, and the peak acceleration over the plant's limit;
* ground truth: the true signed distance over *all* pairs, from a separate
  :class:`DistanceModel` that never sees the filter's samples, at
  ``check_rate`` (1 kHz) along the executed trajectory, with moving
  obstacles placed at each sub-step's time; on the exact meshes when the
  filter checks their convex hulls (:class:`TrueClearance`);
* success: the final waypoint reached within ``goal_tolerance`` (rad,
  joint-space norm) before ``time_limit`` with no collision (true clearance
  never below 0).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.planner.follower import FollowerConfig, WaypointFollower
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.planner.replan import RouteShifter
from cbf_filter.tools.lagging_arm import CommandPeaks, LaggingArm, plant_limits
from cbf_filter.core.robot.description import DescriptionError, locate, resolve_uri
from cbf_filter.core.robot.model import Robot, RobotLoadError
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries
from cbf_filter.core.obstacles.scene import Scene, load_scene, scene_from_dict

__all__ = ["FollowerConfig", "WaypointFollower", "run_trial", "run_bench", "bench_world",
           "perturbed_scene", "trial_world"]


# --------------------------------------------------------------------------- set-up
def scene_joint_order(robot: Robot, scene: Scene, q: np.ndarray) -> np.ndarray:
    """A scene vector (in ``scene.joints`` order) in the robot's joint order."""
    order = scene.joints or robot.joint_names
    d = dict(zip(order, np.asarray(q, float)))
    missing = [j for j in robot.joint_names if j not in d]
    if missing:
        raise ValueError(f"scene '{scene.name}' gives no value for joint '{missing[0]}'")
    return np.array([d[j] for j in robot.joint_names])


def load_robot_for(scene: Scene, urdf: str | None = None, package_paths: Sequence[str] = (),
                   srdf: str | None = None, collision_geometry: str = "hull") -> Robot:
    """The robot of a benchmark: ``urdf``, else the scene's ``robot`` field,
    else the package's Gen3; joints from the scene file."""
    path, srdf_path = robot_files(scene, urdf, package_paths, srdf)
    return Robot.from_file(path, srdf_path=srdf_path, joints=scene.joints or None,
                           package_dirs=list(package_paths), collision_geometry=collision_geometry)


def robot_files(scene: Scene, urdf: str | None = None, package_paths: Sequence[str] = (),
                srdf: str | None = None) -> tuple[Path, Path | None]:
    """(URDF, SRDF or None) of a scene's robot: the options win over the
    scene's ``robot``/``srdf`` fields (resolved like mesh URIs, relative to
    the scene file), which win over the package's Gen3."""
    base = str(Path(scene.source).parent) if scene.source and scene.source != "<dict>" else None
    try:
        if urdf:
            path = resolve_uri(urdf, package_paths, "URDF")
        elif scene.robot:
            path = locate(scene.robot, f"scene '{scene.name}': robot", package_paths, base)
        else:
            path = default_urdf()
        srdf_uri = srdf or (scene.srdf if not urdf else None)
        srdf_path = (locate(srdf_uri, "SRDF", package_paths, None if srdf else base)
                     if srdf_uri else None)
    except DescriptionError as exc:
        raise RobotLoadError(str(exc)) from None
    return path, srdf_path


def rigid_group(name: str) -> str:
    head, sep, tail = name.partition("_")
    return head if sep and head and not tail.isdigit() else name


def perturbed_scene(scene: Scene, rng: np.random.Generator, amount: float) -> Scene:
    """A copy with every static rigid group shifted by up to ``amount`` m."""
    d = scene.to_dict()
    d["name"] = scene.name
    shifts: dict[str, np.ndarray] = {}
    for o in d["obstacles"]:
        if o.get("motion") is not None or amount <= 0:
            continue
        g = rigid_group(o["name"])
        if g not in shifts:
            v = rng.standard_normal(3)
            shifts[g] = v / np.linalg.norm(v) * amount * rng.random()
        o["position"] = (np.asarray(o["position"]) + shifts[g]).tolist()
    return scene_from_dict(d, source=scene.source or "<perturbed>")


@dataclass(frozen=True)
class BenchRobot:
    """The robot of a benchmark: its URDF (None: the scene's ``robot``, else
    the package's Gen3), package folders, SRDF, and the collision geometry
    the filter checks (the true clearance always uses the meshes)."""

    urdf: str | None = None
    package_paths: tuple[str, ...] = ()
    srdf: str | None = None
    collision_geometry: str = "hull"

    def load(self, scene: Scene, collision_geometry: str | None = None) -> Robot:
        """:func:`load_robot_for` of ``scene`` (``collision_geometry`` overrides this one's)."""
        return load_robot_for(scene, self.urdf, self.package_paths, self.srdf,
                              collision_geometry or self.collision_geometry)


@dataclass(frozen=True)
class ArmPlant:
    """The simulated arm's acceleration limits (:func:`plant_limits`: rad/s²
    for every joint, ``inf``, or a joint_limits.yaml file) and whether the
    filter is told them (else it keeps its configuration's)."""

    spec: str
    tell_filter: bool = True


@dataclass(frozen=True)
class TrialOptions:
    """How a trial is set up and measured: the random start and obstacle
    shifts (rad per joint, m), the rate of the true-clearance sub-steps (Hz),
    the time limit (s; None: the scene's), whether the trace is kept, and
    ``cloud`` (:class:`.cloud.CloudOptions`): the filter sees no primitive
    obstacle, only the simulated camera's clouds (None: the scene's shapes)."""

    start_perturbation: float = 0.05
    obstacle_perturbation: float = 0.005
    check_rate: float = 1000.0
    time_limit: float | None = None
    keep_trace: bool = True
    cloud: Any = None


# --------------------------------------------------------------------------- trials
@dataclass
class TrialTrace:
    t: np.ndarray
    clearance: np.ndarray  # true min clearance over each tick's sub-steps (m)
    barrier: np.ndarray  # barrier value at q_k (m), NaN when no barrier was built
    path: list


@dataclass
class TrialResult:
    seed: int
    success: bool
    collided: bool
    min_clearance_m: float
    time_to_goal_s: float | None
    ticks: int
    tick_ms: dict
    fast_path_share: float
    fallbacks: int
    stage_ms: dict = field(default_factory=dict)
    trace: TrialTrace | None = None
    replans: int = 0  # route shifts the follower made (0 unless replanning is on)
    constructed_ms: list = field(default_factory=list, repr=False)  # ticks that built a barrier
    cloud: object = field(default=None, repr=False)  # CloudStats of a cloud run (else None)
    # The tick's CPU time (ms, time.thread_time: this thread's, what a busy
    # neighbour on the shared cores adds to the wall time stays out of it).
    cpu_ms: list = field(default_factory=list, repr=False)
    peak_accel: float = math.nan  # rad/s²: max_j,k |u_k − u_{k−1}|_j / dt
    peak_jerk: float = math.nan  # rad/s³: max_j,k |u_k − 2u_{k−1} + u_{k−2}|_j / dt²
    # max_j (peak |Δu_j|/dt) / a_j of the plant (≤ 1: within its limits; nan: no limits)
    peak_accel_ratio: float = math.nan
    constructed_cpu_ms: list = field(default_factory=list, repr=False)  # their CPU time
    kept: int = 0  # constructed ticks that kept the previous barrier (reuse_fraction)

    @property
    def constructed_tick_ms(self) -> dict:
        return _stats(self.constructed_ms)

    def to_json(self) -> dict:
        return {"seed": self.seed, "success": self.success, "collided": self.collided,
                "min_clearance_m": self.min_clearance_m, "time_to_goal_s": self.time_to_goal_s,
                "ticks": self.ticks, "tick_ms": self.tick_ms,
                "fast_path_share": self.fast_path_share, "fallbacks": self.fallbacks,
                "stage_ms_median": self.stage_ms, "replans": self.replans,
                "constructed_tick_ms": self.constructed_tick_ms,
                "peak_accel": self.peak_accel, "peak_jerk": self.peak_jerk,
                "peak_accel_ratio": self.peak_accel_ratio, "kept": self.kept}


class TrueClearance:
    """Ground-truth clearance ``min_p d_p(q)`` over all pairs, on the exact
    shapes, at a fraction of the cost of exact meshes everywhere.

    ``filter_model`` is a model of the same pairs whose shapes contain the
    exact ones (the hulls): its distance is a lower bound of the exact one.
    Pairs whose bound is below ``exact_below`` get their exact (mesh)
    distance; the result is therefore exact whenever the true clearance is
    below ``exact_below`` (all that a collision or a min clearance needs),
    and a lower bound that is at least ``exact_below`` otherwise. Without an
    ``exact_model`` it is the plain all-pairs minimum of ``filter_model``."""

    def __init__(self, filter_model: DistanceModel, exact_model: DistanceModel | None = None,
                 exact_below: float = 0.01) -> None:
        self.bound, self.exact, self.exact_below = filter_model, exact_model, exact_below

    def update_placements(self, placements: list) -> None:
        self.bound.update_placements(placements)
        if self.exact is not None:
            self.exact.update_placements(placements)

    def __call__(self, q: np.ndarray) -> float:
        d = self.bound.pair_distances(q)
        if not d.size:
            return math.inf
        if self.exact is None:
            return float(d.min())
        close = d < self.exact_below
        if not close.any():
            return float(d.min())
        exact = float(self.exact.some_pair_distances(q, close).min())
        return float(min(exact, d[~close].min())) if (~close).any() else float(exact)


def _stats(x: Sequence[float]) -> dict:
    a = np.asarray(x, float)
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def trial_world(robot: Robot, scene: Scene, seed: int, start_perturbation: float = 0.05,
                obstacle_perturbation: float = 0.005) -> tuple[np.ndarray, Scene]:
    """Trial ``seed``'s perturbed start (robot joint order) and perturbed scene."""
    rng = np.random.default_rng(seed)
    q = scene_joint_order(robot, scene, scene.start) + rng.uniform(-1, 1, robot.n) * start_perturbation
    return np.clip(q, robot.lower, robot.upper), perturbed_scene(scene, rng, obstacle_perturbation)


@dataclass
class _TrialLog:
    """What the ticks of one trial did, tick by tick (a :class:`TrialResult`'s raw data)."""

    ts: list = field(default_factory=list)
    hs: list = field(default_factory=list)  # true min clearance over the tick (m)
    bs: list = field(default_factory=list)  # barrier value at the tick's q (m)
    paths: list = field(default_factory=list)
    tick_ms: list = field(default_factory=list)
    built_ms: list = field(default_factory=list)  # ticks that built a barrier
    built_cpu_ms: list = field(default_factory=list)  # their CPU time (thread_time)
    cpu_ms: list = field(default_factory=list)  # the tick's CPU time (thread_time)
    stages: dict = field(default_factory=dict)
    peaks: CommandPeaks | None = None  # the commands' peak acceleration and jerk
    fast: int = 0
    fallbacks: int = 0
    kept: int = 0

    def add(self, t: float, res, ms: float, cpu_ms: float, h_tick: float) -> None:
        if self.peaks is not None:
            self.peaks.add(res.u)
        self.tick_ms.append(ms)
        self.cpu_ms.append(cpu_ms)
        if res.path == "constructed":
            self.built_ms.append(ms)
            self.built_cpu_ms.append(cpu_ms)
        for key, v in res.times.items():
            self.stages.setdefault(key, []).append(v)
        self.fast += res.path == "fast"
        self.kept += res.kept
        self.fallbacks += res.path == "fallback"
        self.ts.append(t)
        self.hs.append(h_tick)
        self.bs.append(res.barrier_value)
        self.paths.append(res.path)

    def result(self, seed: int, min_h: float, reached_at: float | None, keep_trace: bool,
               replans: int, cloud_stats, peaks: tuple | None = None) -> TrialResult:
        ticks, collided = len(self.tick_ms), min_h < 0.0
        trace = (TrialTrace(np.array(self.ts), np.array(self.hs), np.array(self.bs), self.paths)
                 if keep_trace else None)
        out = TrialResult(int(seed), bool(reached_at is not None and not collided),
                           bool(collided), float(min_h), reached_at, ticks,
                           _stats(self.tick_ms), self.fast / ticks if ticks else 0.0,
                           int(self.fallbacks),
                           {key: float(np.median(v)) for key, v in self.stages.items()}, trace,
                           replans, self.built_ms, cloud_stats, self.cpu_ms,
                           *(peaks or (math.nan,) * 3), self.built_cpu_ms)
        out.kept = self.kept
        return out


def _timed_step(filt: SafetyFilter, feed, q: np.ndarray, u_nom: np.ndarray,
                t: float, v_arm: np.ndarray | None = None) -> tuple:
    """One filter tick as the node runs it, with its wall and CPU time [ms]:
    the newest cloud first (a cloud run), zero until there is one.

    Returns:
        ``(result, wall ms, CPU ms)``; the CPU time is this thread's
        (``time.thread_time``), which a busy neighbour on shared cores does not inflate.
    """
    snap = feed.update(t, q) if feed is not None else None
    c0, cc0 = time.perf_counter(), time.thread_time()
    if snap is not None:
        filt.set_cloud(snap, feed.speed)
    if feed is not None and filt.cloud is None:
        res = filt.zero("waiting for the first cloud")  # the node's 'waiting'
    else:
        res = filt.step(q, u_nom, t) if v_arm is None else filt.step(q, u_nom, t, v_arm=v_arm)
    return res, (time.perf_counter() - c0) * 1e3, (time.thread_time() - cc0) * 1e3


def _true_clearance(robot: Robot, sc: Scene, truth_robot: Robot | None):
    """``h(q, t)``: the true clearance at ``q`` with the moving obstacles
    placed at time ``t`` (:class:`TrueClearance` on ``truth_robot``'s shapes)."""
    obs = obstacle_geometries(sc, 0.0)
    truth = TrueClearance(DistanceModel(robot, obs), DistanceModel(truth_robot, obs)
                          if truth_robot is not None and truth_robot is not robot else None)
    moving = sc.has_moving()

    def true_h(q: np.ndarray, t: float) -> float:
        if moving:
            truth.update_placements([o.se3_at(t) for o in sc.obstacles])
        return truth(q)
    return true_h


def run_trial(robot: Robot, scene: Scene, config: FilterConfig, seed: int,
              follower: FollowerConfig | None = None, options: TrialOptions | None = None, *,
              truth_robot: Robot | None = None,
              arm_acceleration: np.ndarray | None = None) -> tuple[TrialResult, list]:
    """One closed-loop trial (``options``: :class:`TrialOptions`, default its
    defaults). ``truth_robot`` (default ``robot``) is the model
    the true clearance is measured on: the exact meshes when the filter
    uses their hulls, so that "no collision" is about the real shape.
    With ``options.cloud`` the filter sees only the simulated camera's clouds
    (passthrough needs none).
    The true clearance of a tick is the minimum over ``ceil(check_rate·dt)``
    equal sub-steps of ``q + u·s`` (``q̇ = u`` is constant over the tick), or,
    with ``arm_acceleration`` (rad/s² per joint, robot order), of the lagging
    arm's 1 kHz steps (:class:`~cbf_filter.tools.lagging_arm.LaggingArm`)."""
    opt = options or TrialOptions()
    cloud = opt.cloud
    q, sc = trial_world(robot, scene, seed, opt.start_perturbation, opt.obstacle_perturbation)
    waypoints = [scene_joint_order(robot, scene, w) for w in scene.waypoints]
    filt = SafetyFilter(robot, None if cloud is not None else sc, replace(config, seed=int(seed)))
    feed = None
    if cloud is not None and config.method != "passthrough":
        from .cloud import CloudFeed
        feed = CloudFeed(robot, sc, cloud, int(seed))
    true_h = _true_clearance(robot, sc, truth_robot)
    shifter = None
    if follower is not None and follower.replan.enabled:
        shifter = RouteShifter.for_scene(robot, sc, follower.replan)
    fol = WaypointFollower(waypoints, robot.velocity, robot.continuous, scene.goal_tolerance,
                           follower, shifter)
    dt = config.dt
    sub = max(1, int(math.ceil(opt.check_rate * dt)))
    limit = scene.time_limit if opt.time_limit is None else opt.time_limit
    max_ticks = int(math.ceil(limit / dt))
    log, min_h, reached_at = _TrialLog(peaks=CommandPeaks(robot.n, dt)), true_h(q, 0.0), None
    arm = LaggingArm(arm_acceleration) if arm_acceleration is not None else None
    for k in range(max_ticks):
        t = k * dt
        if fol.arrived(q):
            reached_at = t
            break
        res, ms, cpu = _timed_step(filt, feed, q, fol.command(q, t), t,
                                   None if arm is None else arm.v)
        if arm is None:
            h_tick = min(math.inf, *(true_h(q + res.u * (dt * s / sub), t + dt * s / sub)
                                     for s in range(1, sub + 1)))
            q = q + res.u * dt
        else:
            q, h_tick, _ = arm.tick(q, res.u, t, dt, lambda x, s: (true_h(x, s), None))
        min_h = min(min_h, h_tick)
        log.add(t, res, ms, cpu, h_tick)
    else:
        if fol.arrived(q):
            reached_at = max_ticks * dt
    replans = sum(1 for r in fol.replans if np.any(r[1]))
    return (log.result(seed, min_h, reached_at, opt.keep_trace, replans,
                       feed.stats if feed is not None else None,
                       log.peaks.figures(arm_acceleration) if log.peaks else None), log.tick_ms)


def summarize(trials: Sequence[TrialResult], all_ticks: Sequence[float]) -> dict:
    K = len(trials)
    return {"success_rate": sum(t.success for t in trials) / K if K else 0.0,
            "collision_rate": sum(t.collided for t in trials) / K if K else 0.0,
            "min_clearance_m": float(min(t.min_clearance_m for t in trials)) if K else math.nan,
            "tick_ms_median": float(np.median(all_ticks)) if len(all_ticks) else math.nan,
            "tick_ms_p99": float(np.percentile(all_ticks, 99)) if len(all_ticks) else math.nan,
            **_cpu_summary([c for t in trials for c in t.cpu_ms])}


def _cpu_summary(cpu: list) -> dict:
    """The tick's CPU-time median and p99 (ms; none without ticks)."""
    if not cpu:
        return {}
    return {"tick_cpu_ms_median": float(np.median(cpu)),
            "tick_cpu_ms_p99": float(np.percentile(cpu, 99))}


def bench_world(scene_name: str, config: FilterConfig,
                robot_spec: BenchRobot = BenchRobot()) -> tuple[Scene, Robot, Robot, float]:
    """What every trial of a benchmark shares: (scene, the filter's robot, the
    robot the true clearance is measured on, load time in s). Also used by
    ``cbf-filter sweep``, so that a sweep's trial is the bench's trial."""
    scene = load_scene(scene_path(scene_name))
    if scene.start is None or not scene.waypoints:
        raise ValueError(f"scene '{scene.name}' needs a start and waypoints for the benchmark")
    t_load = time.perf_counter()
    robot = robot_spec.load(scene)
    SafetyFilter(robot, scene, config)  # what a node does before its first tick
    load_s = time.perf_counter() - t_load
    truth = robot
    if robot.hull_count:
        truth = robot_spec.load(scene, "mesh")
        truth.self_pairs = list(robot.self_pairs)  # the same pairs, exact shapes
    return scene, robot, truth, load_s


def run_bench(scene_name: str, config: FilterConfig, trials: int = 20, seed: int = 0, *,
              robot_spec: BenchRobot = BenchRobot(), follower: FollowerConfig | None = None,
              progress: bool = True, arm: ArmPlant | None = None,
              options: TrialOptions | None = None) -> tuple[dict, list[TrialResult]]:
    """K trials of one scene and method.

    Args:
        scene_name: a scene name (config/scenes) or file.
        config: the filter's configuration (its seed is set per trial).
        trials: K; the seeds are ``seed, seed + 1, ...``.
        seed: the first trial's seed.
        robot_spec: the robot (:class:`BenchRobot`).
        follower: the nominal follower's settings (None: its defaults).
        progress: show a progress bar.
        arm: the plant's acceleration limits (:class:`ArmPlant`); told to
            the filter (``acceleration``, ``jerk``) or not (then it keeps
            ``config``'s: the instant-velocity model when none).
        options: every trial's :class:`TrialOptions` (``cloud``: the filter
            sees only the camera's clouds).

    Returns:
        (the JSON dict, the trial results).
    """
    scene, robot, truth, load_s = bench_world(scene_name, config, robot_spec)
    arm_acceleration = arm.spec if arm is not None else None
    tell_filter = arm.tell_filter if arm is not None else True
    plant = plant_limits(arm_acceleration, robot) if arm_acceleration is not None else None
    if plant is not None and tell_filter and plant.limited:
        config = replace(config, acceleration=tuple(plant.acceleration.tolist()),
                         jerk=tuple(plant.jerk.tolist()) if plant.has_jerk else ()).validate()
    arm_steps = plant.acceleration if plant is not None and plant.limited else None
    results, all_ticks = [], []
    seeds = [seed + i for i in range(trials)]
    it = seeds
    if progress:
        from tqdm import tqdm
        it = tqdm(seeds, desc=f"{scene.name}/{config.method}", unit="trial", leave=False)
    for s in it:
        r, tk = run_trial(robot, scene, config, s, follower, options, truth_robot=truth,
                          arm_acceleration=arm_steps)
        results.append(r)
        all_ticks.extend(tk)
        if progress:
            it.set_postfix(ok=sum(x.success for x in results), coll=sum(x.collided for x in results))
    summary = summarize(results, all_ticks)
    built = [t for r in results for t in r.constructed_ms]
    summary["constructed_tick_ms_p99"] = (float(np.percentile(built, 99)) if built else math.nan)
    summary["constructed_ticks"] = len(built)
    summary["kept_ticks"] = sum(r.kept for r in results)  # of them, barrier kept
    summary["load_s"] = load_s
    if plant is not None:  # (a run without a plant limit keeps its JSON)
        summary.update(_peaks_summary(results))
        cpu = [t for r in results for t in r.constructed_cpu_ms]
        summary["constructed_tick_cpu_ms_p99"] = float(np.percentile(cpu, 99)) if cpu else math.nan
    out = {"scene": scene.name, "method": config.method, "robot": robot.source,
           "robot_name": robot.name,
           # what the filter checked: hulls of meshes, exact meshes, or the
           # URDF's own primitives (no mesh to replace)
           "collision_geometry": (robot.collision_geometry if robot.hull_count
                                  or robot.collision_geometry == "mesh" else "primitives"),
           "truth_geometry": truth.collision_geometry,
           "config": {k: v for k, v in config.__dict__.items()},
           "follower": {"replan": bool(follower is not None and follower.replan.enabled)},
           "samples": config.sample_count() if config.method == "sampled_cbf" else 0,
           "trials": [r.to_json() for r in results], "summary": summary}
    if plant is not None:
        out["arm_acceleration"] = {"spec": str(arm_acceleration), "source": plant.source,
                                   "acceleration": plant.acceleration.tolist(),
                                   "jerk": plant.jerk.tolist(), "filter_told": bool(tell_filter)}
    cloud = options.cloud if options is not None else None
    if cloud is not None:  # (a primitives run's JSON stays what it was)
        from .cloud import stats_json
        out["obstacles"] = "cloud"
        out["cloud"] = dict(cloud.to_json(scene), **stats_json(
            [r.cloud for r in results if r.cloud is not None]))
        # no collision and the goal not reached: stopped in front of what blocks the way
        summary["stopped_safely"] = sum(not r.collided and not r.success for r in results)
    return out, results


def _peaks_summary(trials: Sequence[TrialResult]) -> dict:
    """The largest peak commanded acceleration, jerk and acceleration / limit
    over the trials (nan where none)."""
    def top(name: str) -> float:
        vals = [getattr(t, name) for t in trials if math.isfinite(getattr(t, name))]
        return float(max(vals)) if vals else math.nan
    return {"peak_accel": top("peak_accel"), "peak_jerk": top("peak_jerk"),
            "peak_accel_ratio": top("peak_accel_ratio")}
