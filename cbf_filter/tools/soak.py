"""``cbf-filter soak``: a long closed-loop run of one ``SafetyFilter`` under
random commands, random obstacle motion and injected bad input (issue 7).

Per tick ``k`` (``t = k·dt``):

* the nominal command is a proportional pull towards a target (the scene's
  start and waypoints in turn, each with a random offset, a new one on
  arrival or after ``--hold`` s) plus a random walk in velocity
  (Ornstein-Uhlenbeck, ``--walk`` × the velocity limits), sometimes larger
  than the limits; at rate ``--bad-rate`` it is replaced by garbage (NaN,
  ±Inf, 1e308, a wrong length, empty);
* the obstacles move by the scene's own motion plus a random smooth jitter
  (one random sinusoid per obstacle, amplitude ≤ ``--jitter`` m, known to the
  filter through its speed bound like any scene motion; parts made of several
  pieces, the scene's passages, by ≤ ``--part-jitter``); every ``--reshuffle``
  s one single-piece obstacle that is more than 5 cm from the arm is moved by up to 1 cm
  through ``Scene.add_or_replace`` (the filter rebuilds its pair structure);
* ``u = filter.step(q, u_nom, t)``, the arm integrates ``q̇ = u`` exactly;
* ground truth: the true ``h`` (all pairs, a separate ``DistanceModel``) at
  ``--substeps`` points along the tick's segment, the robot and the
  obstacles both moving. A collision is a tick with ``h < 0`` at any of them.

Reported: collisions (must be 0), NaN outputs (0), over-limit outputs (0),
garbage that leaked (an injected tick whose command is not zero; 0), paths,
fallbacks and their reasons, tick time median/p99/max, and memory: RSS and
Python's allocated blocks at start, after warm-up and at the end, with the
least-squares slope after warm-up. Exit status 1 if any of the "must be 0"
counts is not 0, 2 on a usage error, else 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .lagging_arm import SoakPlant
from .realtime_arm import RealTime, segment_truth
from .robot_args import add_robot_args
from .soak_report import MemoryTrace, Tally, build_report
from .soak_report import format_report, rss_mb  # noqa: F401 (re-exported)

PROG = "cbf-filter soak"


# --------------------------------------------------------------- helpers
def _jitter_motion_cls():
    from cbf_filter.core.obstacles.scene import Motion, Sinusoid

    @dataclass(eq=False)
    class Jittered(Motion):
        """The scene's own motion (or none) plus one random sinusoid."""

        base: Motion | None
        extra: Sinusoid

        def offset(self, t: float) -> np.ndarray:
            off = self.extra.offset(t)
            return off if self.base is None else off + self.base.offset(t)

        def velocity(self, t: float) -> np.ndarray:
            v = self.extra.velocity(t)
            return v if self.base is None else v + self.base.velocity(t)

        def max_speed(self) -> float:
            return self.extra.max_speed() + (self.base.max_speed() if self.base else 0.0)

        def max_displacement(self) -> float:
            return self.extra.max_displacement() + (
                self.base.max_displacement() if self.base else 0.0)

        def to_dict(self) -> dict:
            return {"base": None if self.base is None else self.base.to_dict(),
                    "jitter": self.extra.to_dict()}

    return Jittered, Sinusoid


def add_jitter(scene, rng: np.random.Generator, amplitude: float,
               part_amplitude: float = 0.001) -> None:
    """Give every rigid part an extra random sinusoid of amplitude ≤ ``amplitude``
    (m). The pieces of one part (``board_top``, ``board_left`` …; see
    ``bench.runner.rigid_group``) share it: moving them independently would
    shrink the window itself below the wrist's size, a crush no filter can
    avoid. A part of several pieces (a board with a window, a shelf) moves
    by at most ``part_amplitude``: it forms the scene's passage (4.2 mm per
    side in the window), and a passage that swings by more than its own
    clearance while the arm is in it crushes the arm whatever the filter
    does (docs/benchmarks.md, "Single measurements")."""
    if amplitude <= 0:
        return
    from .bench.runner import rigid_group

    Jittered, Sinusoid = _jitter_motion_cls()
    single = single_piece(scene)
    shared: dict[str, object] = {}
    for ob in list(scene.obstacles):
        group = rigid_group(ob.name)
        if group not in shared:
            direction = rng.standard_normal(3)
            direction /= np.linalg.norm(direction)
            amp = amplitude if single[ob.name] else min(amplitude, part_amplitude)
            shared[group] = Sinusoid(direction * rng.uniform(0.2, 1.0) * amp,
                                     float(rng.uniform(0.1, 1.0)), float(rng.uniform(0, 2 * math.pi)))
        scene.add_or_replace(replace(ob, motion=Jittered(ob.motion, shared[group])))


def single_piece(scene) -> dict[str, bool]:
    """Obstacle name → whether its rigid part (``bench.runner.rigid_group``)
    is that one obstacle alone."""
    from .bench.runner import rigid_group

    pieces = Counter(rigid_group(o.name) for o in scene.obstacles)
    return {o.name: pieces[rigid_group(o.name)] == 1 for o in scene.obstacles}


class Placer:
    """Obstacle placements at time t without building a ``Pose`` per call
    (the ground truth asks for them ``substeps`` times per tick)."""

    def __init__(self, scene) -> None:
        import pinocchio as pin

        self._se3 = pin.SE3
        self.base = [o.pose.to_se3() for o in scene.obstacles]
        self.motions = [o.motion for o in scene.obstacles]
        self.moving = any(m is not None for m in self.motions)

    def at(self, t: float) -> list:
        out = []
        for M, m in zip(self.base, self.motions):
            if m is None:
                out.append(M)
            else:
                out.append(self._se3(M.rotation, M.translation + m.offset(t)))
        return out


def garbage(rng: np.random.Generator, n: int) -> tuple[str, np.ndarray]:
    kind = rng.choice(["nan", "inf", "-inf", "huge", "short", "long", "empty"])
    u = rng.uniform(-1, 1, n)
    if kind == "nan":
        u[rng.integers(n)] = math.nan
    elif kind == "inf":
        u[rng.integers(n)] = math.inf
    elif kind == "-inf":
        u[:] = -math.inf
    elif kind == "huge":
        u[rng.integers(n)] = 1e308
    elif kind == "short":
        u = u[: n - 1]
    elif kind == "long":
        u = np.append(u, 0.1)
    else:
        u = np.array([])
    return str(kind), u


def clear_start(robot, dm, q0: np.ndarray, rng: np.random.Generator, need: float) -> np.ndarray:
    """``q0`` if its clearance is at least ``need``, else the nearest of a few
    random perturbations that is (the loop must not start in contact)."""
    if dm.h(q0) >= need:
        return q0
    for scale in (0.05, 0.1, 0.2, 0.4, 0.8):
        for _ in range(200):
            q = robot.clamp_positions(q0 + rng.normal(0, scale, q0.shape))
            if dm.h(q) >= need:
                return q
    raise ValueError(f"no configuration with clearance >= {need} m near the scene start")


# ------------------------------------------------------------------ run
@dataclass
class SoakOptions:
    ticks: int = 100000
    scene: str = "window_moving"
    seed: int = 0
    method: str = "sampled_cbf"
    fallback: str = "zero"
    samples: int = 0
    rate_hz: float = 100.0
    substeps: int = 4
    bad_rate: float = 0.005
    jitter: float = 0.005
    part_jitter: float = 0.001
    reshuffle: float = 2.0
    hold: float = 4.0
    walk: float = 0.3
    gain: float = 2.0
    warmup: int = 0  # 0 = min(2000, ticks // 10)
    memory_every: int = 500
    progress: bool = True
    config: dict = field(default_factory=dict)  # further FilterConfig fields (--set)
    urdf: str | None = None  # the robot (robot_args.RobotFiles; default the Gen3)
    srdf: str | None = None
    package_path: list = field(default_factory=list)
    realtime: bool = False  # ticks paced on the wall clock; the arm follows each command's profile
    load: int = 0  # busy processes beside the run (main() runs them)
    # the arm's acceleration limits (rad/s², inf or a joint_limits.yaml; None: the instant arm)
    arm_acceleration: str | None = None
    filter_limits: str = "same"  # same: the filter is told the arm's limits; none: not


@dataclass
class Nominal:
    """The soak's nominal command: a proportional pull towards a target (the
    scene's start and waypoints in turn, each with a random offset, a new one
    on arrival or after ``hold`` s on average) plus an Ornstein-Uhlenbeck walk
    in velocity; now and then beyond the limits, at ``bad_rate`` garbage."""

    opt: SoakOptions
    rng: np.random.Generator
    vmax: np.ndarray
    targets: list[np.ndarray]
    theta: float = 1.0  # 1/s, OU mean reversion

    def __post_init__(self) -> None:
        self.target_i, self.target, self.target_until = 0, self.targets[0].copy(), 0.0
        self.walk = np.zeros(len(self.vmax))

    def command(self, q: np.ndarray, t: float, dt: float) -> tuple[np.ndarray, str | None]:
        """``(u_nom, bad)`` at state ``q`` and time ``t``; ``bad`` the kind of
        garbage that replaced the command, or None."""
        opt, rng, vmax, n = self.opt, self.rng, self.vmax, len(self.vmax)
        if t >= self.target_until or np.linalg.norm(self.target - q) < 0.05:
            self.target_i = (self.target_i + 1) % len(self.targets)
            self.target = self.targets[self.target_i] + rng.normal(0, 0.15, n)
            self.target_until = t + opt.hold * rng.uniform(0.5, 1.5)
        theta = self.theta
        self.walk += -theta * self.walk * dt + opt.walk * vmax * math.sqrt(2 * theta * dt) \
            * rng.standard_normal(n)
        u_nom = np.clip(opt.gain * (self.target - q), -vmax, vmax) + self.walk
        if rng.random() < 0.01:
            u_nom = u_nom * rng.uniform(1.5, 10.0)  # beyond the limits now and then
        if rng.random() < opt.bad_rate:
            bad, u_nom = garbage(rng, n)
            return u_nom, bad
        return u_nom, None


def reshuffle(scene, truth, single: dict[str, bool], q: np.ndarray,
              rng: np.random.Generator) -> bool:
    """Move one single-piece obstacle that is more than 5 cm from the arm at
    ``q`` by up to 1 cm (a scene change; moving one piece of a board would
    reshape the passage itself). True when one was moved."""
    d = truth.pair_distances(q)
    far = {truth.pairs[i].name_b for i in range(len(d)) if truth.pairs[i].kind == "obstacle"
           and single[truth.pairs[i].name_b]}
    for i, p in enumerate(truth.pairs):
        if p.kind == "obstacle" and d[i] < 0.05:
            far.discard(p.name_b)
    if not far:
        return False
    name = sorted(far)[rng.integers(len(far))]
    ob = scene.get(name)
    shift = rng.normal(0, 1, 3)
    shift *= rng.uniform(0, 0.01) / np.linalg.norm(shift)
    scene.add_or_replace(replace(ob, pose=ob.pose.translated(shift)))
    return True


class Truth:
    """Ground truth on the scene's exact geometry (a ``DistanceModel`` of its
    own), kept in step with the scene's changes."""

    def __init__(self, robot, scene) -> None:
        from cbf_filter.core.distance.model import DistanceModel
        from cbf_filter.core.filter.safety_filter import obstacle_geometries

        self.scene, self._geometries = scene, obstacle_geometries
        self.model = DistanceModel(robot, obstacle_geometries(scene, 0.0))
        self.version = scene.version
        self.placer = Placer(scene)

    def sync(self, t: float) -> None:
        """Take the scene's changes (obstacles placed at ``t``)."""
        if self.scene.version != self.version:
            self.model.set_obstacles(self._geometries(self.scene, t))
            self.version = self.scene.version
            self.placer = Placer(self.scene)


def _progress(opt: SoakOptions, out):
    """A tqdm bar over the ticks, or None (``progress`` off, or no tqdm)."""
    if not opt.progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=opt.ticks, desc="soak", unit="tick", file=out, mininterval=1.0,
                dynamic_ncols=True)


class _SoakRun:
    """One soak: the scene (jittered), the filter, the ground truth, the
    nominal command and the tallies, stepped one tick at a time."""

    def __init__(self, opt: SoakOptions, trace: list | None) -> None:
        from cbf_filter.core.paths import scene_path
        from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
        from cbf_filter.core.obstacles.scene import load_scene

        from .robot_args import RobotFiles

        self.opt, self.trace = opt, trace
        rng = self.rng = np.random.default_rng(opt.seed)
        scene = self.scene = load_scene(scene_path(opt.scene))
        robot = self.robot = RobotFiles(opt.urdf, opt.srdf, tuple(opt.package_path)).load(scene)
        n = robot.n
        add_jitter(scene, rng, opt.jitter, opt.part_jitter)
        self.single = single_piece(scene)
        cfg = self.cfg = FilterConfig(**{**dict(method=opt.method, samples=opt.samples,
                                                rate_hz=opt.rate_hz, seed=opt.seed,
                                                fallback=opt.fallback), **opt.config})
        self.plant = SoakPlant.for_options(opt.arm_acceleration, opt.filter_limits == "same",
                                            opt.realtime, robot, cfg)
        if self.plant is not None and self.plant.told:
            cfg = self.cfg = self.plant.told
        self.filt = SafetyFilter(robot, scene, cfg)
        self.dt, self.vmax = cfg.dt, self.filt.vmax
        truth = self.truth = Truth(robot, scene)
        self.q = clear_start(robot, truth.model, np.asarray(
            scene.start if scene.start is not None else np.zeros(n), float), rng,
            cfg.margin + 0.01)
        self.nominal = Nominal(opt, rng, self.vmax,
                               [self.q.copy()] + [np.asarray(w, float) for w in scene.waypoints])
        self.warmup = opt.warmup or min(2000, max(1, opt.ticks // 10))
        self.tally, self.memory = Tally(), MemoryTrace()
        self.tick_ms = np.empty(opt.ticks)
        self.next_shuffle = opt.reshuffle
        self.lower = np.where(np.isfinite(robot.lower), robot.lower, -np.inf)
        self.upper = np.where(np.isfinite(robot.upper), robot.upper, np.inf)
        self.clock: RealTime | None = None

    def tick(self, k: int) -> None:
        """Tick ``k``: the nominal command, the filter, the ground truth along
        the segment, the arm's motion."""
        opt, tally, clock, truth, dt = self.opt, self.tally, self.clock, self.truth, self.dt
        q = self.q
        t = k * dt if clock is None else clock.wait(k)
        u_nom, bad = self.nominal.command(q, t, dt)
        if bad is not None:
            tally.injected[bad] += 1
        if opt.reshuffle > 0 and t >= self.next_shuffle and len(self.scene):
            self.next_shuffle = t + opt.reshuffle
            if reshuffle(self.scene, truth.model, self.single, q, self.rng):
                tally.counts["scene_changes"] += 1
        # -- the filter (real time: the arm moves on while it computes)
        if clock is not None:
            q = clock.before_step(q, t)
        t0 = time.perf_counter()
        plant = self.plant
        res = self.filt.step(q, u_nom, t) if plant is None else \
            self.filt.step(q, u_nom, t, v_arm=plant.v)
        self.tick_ms[k] = (time.perf_counter() - t0) * 1e3
        u = tally.output(res, bad, self.vmax, self.filt.stop("").u)
        if clock is not None:  # stamped t + D (zero if late); the filter's plan gets it
            u = clock.send(u)
            self.filt.record_command(u, t)
        # -- ground truth along the segment (robot and obstacles moving)
        truth.sync(t)
        if plant is not None:  # the lagging arm, checked at each of its 1 kHz steps
            q_end, h_seg, seg_pair = plant.tick(q, u, t, dt, truth)
        elif clock is None:  # simulated time: the command acts for exactly dt
            h_seg, seg_pair = segment_truth(truth.model, truth.placer, q, u * dt, t, dt,
                                            opt.substeps)
        else:  # real time: the motion since the last check, under the commands that ran
            h_seg, seg_pair = clock.worst
            clock.worst = (math.inf, None)
        tally.truth(k, h_seg, seg_pair, u)
        if self.trace is not None:
            self.trace.append((k, res.path, res.reason, res.h, h_seg,
                               res.closest.label if res.closest else "",
                               float(np.linalg.norm(u)), float(np.linalg.norm(u_nom))
                               if u_nom.shape == (self.robot.n,) else math.nan))
        if plant is not None:
            q = q_end
        else:
            q = q + u * dt if clock is None else clock.after_step(q, u, truth.placer)
        if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            tally.counts["position_limit_ticks"] += 1
        self.q = q


def run_soak(opt: SoakOptions, out=sys.stderr, trace: list | None = None) -> dict:
    """Run the soak (module docstring) and return its report (``build_report``).

    Args:
        opt: the run's options.
        out: where the progress bar goes.
        trace: when given, one tuple per tick is appended (tick, path, reason,
            filter h, true h, closest pair, ‖u‖, ‖u_nom‖).
    """
    from cbf_filter.core.paths import scene_path

    run = _SoakRun(opt, trace)
    tally, memory = run.tally, run.memory
    bar = _progress(opt, out)
    memory.sample(0)
    wall0 = time.perf_counter()
    clock = run.clock = (RealTime(run.truth.model, run.cfg, opt.substeps, wall0)
                         if opt.realtime else None)
    for k in range(opt.ticks):
        run.tick(k)
        if (k + 1) % opt.memory_every == 0 or k + 1 == run.warmup:
            memory.sample(k + 1)
        if bar is not None and (k + 1) % 200 == 0:
            bar.update(200)
            bar.set_postfix(coll=tally.counts["collision_ticks"], fb=tally.paths["fallback"],
                            hmin=f"{tally.h_min_true * 1e3:.1f}mm", refresh=False)
    wall = time.perf_counter() - wall0
    if bar is not None:
        bar.update(opt.ticks - bar.n)
        bar.close()
    memory.sample(opt.ticks)
    report = build_report(opt, str(scene_path(opt.scene)), run.filt, tally, memory, run.tick_ms,
                          wall, run.warmup, clock.report() if clock is not None else None)
    if run.plant is not None:
        report.update(run.plant.report())
        report["ok"] = report["ok"] and report["over_acceleration_outputs"] == 0
    return report


def build_parser() -> argparse.ArgumentParser:
    d = SoakOptions()
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--ticks", type=int, default=d.ticks, help="ticks to run (default %(default)s)")
    p.add_argument("--scene", default=d.scene, help="scene name or YAML path (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--method", default=d.method,
                   choices=("sampled_cbf", "linearized_sdf", "passthrough"))
    p.add_argument("--samples", type=int, default=d.samples, help="N per tick; 0 = from risk")
    p.add_argument("--fallback", default=d.fallback, choices=("zero", "recover"),
                   help="the filter's fallback (default %(default)s)")
    p.add_argument("--rate", dest="rate_hz", type=float, default=d.rate_hz, help="tick rate (Hz)")
    p.add_argument("--substeps", type=int, default=d.substeps,
                   help="ground-truth checks per tick segment (default %(default)s)")
    p.add_argument("--bad-rate", type=float, default=d.bad_rate,
                   help="fraction of ticks with a garbage nominal (default %(default)s)")
    p.add_argument("--jitter", type=float, default=d.jitter,
                   help="random obstacle jitter amplitude (m, default %(default)s)")
    p.add_argument("--part-jitter", type=float, default=d.part_jitter,
                   help="jitter of parts made of several pieces (m, default %(default)s)")
    p.add_argument("--reshuffle", type=float, default=d.reshuffle,
                   help="seconds between moves of a far obstacle; 0 = never")
    p.add_argument("--hold", type=float, default=d.hold, help="mean seconds per target")
    p.add_argument("--walk", type=float, default=d.walk,
                   help="random-walk size (fraction of the velocity limits)")
    p.add_argument("--warmup", type=int, default=d.warmup,
                   help="ticks before the memory baseline; 0 = min(2000, ticks/10)")
    p.add_argument("--set", dest="config", action="append", metavar="FIELD=VALUE", default=[],
                   help="any other FilterConfig field (repeatable)")
    p.add_argument("--json", dest="json_out", default=None, help="write the report here")
    p.add_argument("--write", default=None, metavar="FILE.md",
                   help="also write the figures into FILE.md's measured block --block")
    p.add_argument("--block", default="soak", help="the block's name (default soak)")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--realtime", action="store_true",
                   help="pace the ticks on the wall clock (the arm executes each command from "
                        "its publication to the next, along its validity profile); the filter "
                        "then gets command_validity 1.5 periods and tick_budget 0.6 unless --set")
    p.add_argument("--arm-acceleration", default=None,
                   help="the arm limits each joint's acceleration: rad/s², inf or a "
                        "joint_limits.yaml (a 1 kHz lagging plant; the filter is told)")
    p.add_argument("--filter-limits", default="same", choices=("same", "none"),
                   help="--arm-acceleration: tell the filter the arm's limits or not")
    from .load import add_load_arg
    add_load_arg(p)
    add_robot_args(p)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        ns = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    if ns.ticks < 1 or ns.substeps < 1 or not 0 <= ns.bad_rate <= 1 or ns.jitter < 0:
        print(f"{PROG}: error: need --ticks >= 1, --substeps >= 1, 0 <= --bad-rate <= 1, "
              f"--jitter >= 0", file=sys.stderr)
        return 2
    json_out, write, block = ns.json_out, ns.write, ns.block
    from .bench import parse_set
    from cbf_filter.core.filter.safety_filter import FilterConfig

    try:
        ns.config = parse_set(ns.config, FilterConfig)
        if ns.realtime:  # the node's defaults (filter_node PARAMS)
            ns.config = {"command_validity": 1.5 / ns.rate_hz, "tick_budget": 0.6, **ns.config}
        opt = SoakOptions(**{k: v for k, v in vars(ns).items()
                             if k not in ("json_out", "write", "block")})
        from .load import busy_load
        with busy_load(opt.load):
            report = run_soak(opt)

    except SystemExit as exc:  # parse_set's one-line usage error
        print(f"{PROG}: error: {str(exc).removeprefix('bench: ')}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(format_report(report))
    if "peak_accel" in report:
        print(f"  arm acceleration: filter told {report['filter_told']}, commands beyond a·dt "
              f"{report['over_acceleration_outputs']}, peak commanded acceleration "
              f"{report['peak_accel']:.2f} rad/s², jerk {report['peak_jerk']:.0f} rad/s³")
    if json_out:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps(report, indent=2) + "\n")
    if write:
        from .bench.doc_block import write_measured
        from .soak_report import report_table
        write_measured(Path(write), block, report_table(report), "cbf-filter soak",
                       list(sys.argv[1:] if argv is None else argv))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
