"""Benchmarks: the paper's scenes in closed loop (:mod:`.runner`), the
construction timing of Table II / Fig. 3 (:mod:`.timing`), and tick times
against another commit in one run (:mod:`.compare`, ``python -m
cbf_filter.tools.bench.compare``).

``main(argv)`` is ``cbf-filter bench``::

    bench --scene NAME_OR_FILE --method M [--urdf FILE] [--srdf FILE] [--package-path DIR]
          [--trials K] [--seed S] [--json OUT.json] [--plot OUT.png]
          [--samples N | --risk R] [--rate HZ] [--set FIELD=VALUE ...]
    bench --timing [--json OUT.json] [--plot OUT.png] [--repeats R]
    bench --scene box_in_path --obstacles cloud,primitives [--camera WxH] [--camera-rate HZ]
          [--cloud-latency S] [--max-obstacle-speed V] [--voxel M] [--padding M]
    bench --scene window,shelf_left --arm-acceleration inf,1,2,5,10 [--filter-limits none]

``--arm-acceleration``: the simulated arm limits each joint's acceleration
(one value in rad/s², ``inf``, or a joint_limits.yaml file; a comma list runs
each and prints a table whose first row is the timing reference); the filter
is told the same limits unless ``--filter-limits none``.

``--obstacles cloud``: the filter sees only a simulated depth camera's
clouds (:mod:`.cloud`); a comma list runs each and prints the cloud /
primitives tick-time ratios of each scene and method.

Set ``OPENBLAS_NUM_THREADS=1`` (and OMP_/MKL_) on a shared machine: the
matrices are tiny and BLAS threads fighting for cores cost more than they
gain.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # effective only if numpy is not imported yet

import argparse
import json
import sys

from ..robot_args import add_robot_args
from .scene_defaults import SCENE_FILTER_DEFAULTS


def parse_set(items, config_cls):
    """:func:`cbf_filter.tools.cli.parse_set`, its error as the bench's usage exit."""
    from cbf_filter.tools.cli import parse_set as parse

    try:
        return parse(items, config_cls)
    except ValueError as exc:
        raise SystemExit(f"bench: {exc}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cbf-filter bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", help="scene name (config/scenes) or YAML file; a comma list "
                   "runs each and prints a table (the first row is the timing reference)")
    p.add_argument("--method", default="sampled_cbf", type=_methods,
                   help="sampled_cbf | linearized_sdf | passthrough, or a comma list")
    add_robot_args(p)  # --urdf, --srdf, --package-path (the scene's robot: field without)
    p.add_argument("--collision-geometry", default="hull", choices=("hull", "mesh"),
                   help="what the filter checks (the true clearance always uses the meshes)")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="write results to this file")
    p.add_argument("--write", default=None, metavar="FILE.md",
                   help="also write the printed table (several runs, --arm-acceleration or "
                        "--timing) "
                        "into FILE.md's measured block --block, stamped with the command, "
                        "commit and machine")
    p.add_argument("--block", default=None,
                   help="the block's name (default: acceleration limits with "
                        "--arm-acceleration, else bench)")
    p.add_argument("--plot", help="write a PNG plot to this file")
    p.add_argument("--samples", type=int, default=None, help="N (default: from --risk)")
    p.add_argument("--risk", type=float, default=None, help="target risk ε (default 0.2 → N = 368)")
    p.add_argument("--rate", type=float, default=None, help="tick rate (Hz, default 100)")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="any other FilterConfig field (repeatable)")
    p.add_argument("--start-perturbation", type=float, default=0.05, help="rad per joint")
    p.add_argument("--obstacle-perturbation", type=float, default=0.005, help="m")
    p.add_argument("--time-limit", type=float, default=None,
                   help="s per trial (default: the scene's time_limit)")
    p.add_argument("--replan", action="store_true",
                   help="the follower shifts the rest of its route when the arm stalls (replan.py)")
    p.add_argument("--obstacles", default="primitives", type=_obstacles,
                   help="primitives (the scene's shapes) | cloud (only the simulated camera's "
                        "clouds), or a comma list")
    p.add_argument("--camera", default="320x240", type=_size, help="cloud: image WxH")
    p.add_argument("--camera-rate", type=float, default=30.0, help="cloud: frames per s")
    p.add_argument("--cloud-latency", type=float, default=None,
                   help="cloud: s from a frame's stamp to the filter (default one period)")
    p.add_argument("--max-obstacle-speed", type=float, default=None,
                   help="cloud: m/s (default: the scene's fastest obstacle)")
    p.add_argument("--voxel", type=float, default=0.02, help="cloud: voxel edge (m)")
    p.add_argument("--padding", type=float, default=0.05, help="cloud: self-filter padding (m)")
    p.add_argument("--shadow-depth", type=float, default=0.4,
                   help="cloud: unseen space behind each cell counted as occupied (m, 0 = off)")
    p.add_argument("--arm-acceleration", default=None, type=_accelerations,
                   help="the simulated arm's acceleration limit: rad/s² (every joint), inf, or "
                        "a joint_limits.yaml file (package:// allowed); a comma list runs each")
    p.add_argument("--filter-limits", default="same", choices=("same", "none"),
                   help="--arm-acceleration: tell the filter the arm's limits (same) or not "
                        "(none: the instant-velocity model)")
    p.add_argument("--no-progress", action="store_true")
    from cbf_filter.tools.load import add_load_arg
    add_load_arg(p)
    p.add_argument("--timing", action="store_true", help="construction timing (Table II, Fig. 3)")
    p.add_argument("--repeats", type=int, default=20, help="--timing: builder repeats per cell")
    p.add_argument("--cvxpy-repeats", type=int, default=3)
    p.add_argument("--structures", default="aligned,full", help="--timing: comma list")
    return p


def _methods(text: str) -> list[str]:
    from cbf_filter.core.methods.config import METHODS

    ms = [m for m in text.split(",") if m]
    bad = [m for m in ms if m not in METHODS]
    if bad or not ms:
        raise argparse.ArgumentTypeError(f"unknown method '{bad[0] if bad else text}' "
                                         f"({', '.join(METHODS)})")
    return ms


def _accelerations(text: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"'{text}': expected rad/s² values, inf or a file")
    return items


def _obstacles(text: str) -> list[str]:
    kinds = [k for k in text.split(",") if k]
    if not kinds or any(k not in ("primitives", "cloud") for k in kinds):
        raise argparse.ArgumentTypeError(f"'{text}': expected primitives, cloud or both")
    return kinds


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and int(w) > 0 and int(h) > 0):
        raise argparse.ArgumentTypeError(f"'{text}': expected WIDTHxHEIGHT, e.g. 640x480")
    return int(w), int(h)


def _cloud_options(args):
    from .cloud import CloudOptions
    return CloudOptions(width=args.camera[0], height=args.camera[1], rate_hz=args.camera_rate,
                        latency=args.cloud_latency, max_obstacle_speed=args.max_obstacle_speed,
                        voxel=args.voxel, padding=args.padding, shadow_depth=args.shadow_depth)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    progress = not args.no_progress
    if args.timing:
        from . import timing
        res = timing.run_timing(args.repeats, args.cvxpy_repeats,
                                tuple(s for s in args.structures.split(",") if s),
                                progress=progress)
        print(timing.format_table(res))
        if args.write:
            _write_table(args, timing.markdown(res), sys.argv[1:] if argv is None else argv)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(res, f, indent=1, default=_jsonable)
        if args.plot:
            from .plots import plot_timing
            plot_timing(res, args.plot)
        return 0
    if not args.scene:
        print("bench: give --scene NAME_OR_FILE (or --timing)", file=sys.stderr)
        return 2
    scenes = [x for x in args.scene.split(",") if x]
    arms = args.arm_acceleration or [None]
    runs = [(sc, m, k, a) for sc in scenes for a in arms for m in args.method
            for k in args.obstacles]
    outs = []
    from cbf_filter.tools.load import busy_load
    with busy_load(args.load):
        for sc, m, kind, arm in runs:
            out = run_one(args, sc, m, progress, single=len(runs) == 1, obstacles=kind, arm=arm)
            if out is None:
                return 2
            out["load_processes"] = args.load
            outs.append(out)
    table = None
    if args.arm_acceleration:
        from .suite import accel_table
        table = accel_table(outs)
        print(table)
    elif len(runs) > 1:
        from .suite import cloud_line, cloud_ratios, format_table
        table = format_table(outs)
        print(table)
        for line in cloud_ratios(outs):
            print(line)
        # (a written cloud run keeps what its table has no column for)
        notes = [f"{o['scene']} / {o['method']}: {cloud_line(o).strip()}" for o in outs
                 if o.get("obstacles") == "cloud" and o["method"] != "passthrough"] \
            + cloud_ratios(outs)  # (passthrough reads no cloud)
        table += "\n" + "".join(f"\n- {n}" for n in notes) if notes else ""
    if args.write:
        if table is None:
            print("bench: --write needs a table: several scenes or methods, or "
                  "--arm-acceleration", file=sys.stderr)
            return 2
        _write_table(args, table, sys.argv[1:] if argv is None else argv)
    if args.json:
        from .doc_block import provenance
        measured = provenance()  # the commit, date and machine (cbf-filter bench-table)
        for out in outs:
            out["measured"] = measured
        with open(args.json, "w") as f:
            json.dump(outs[0] if len(outs) == 1 else outs, f, indent=1, default=_jsonable)
    return 0


def _write_table(args, table: str, argv: list[str]) -> None:
    """The printed table into ``--write``'s block ``--block`` (default
    "construction timing" with ``--timing``, "acceleration limits" with
    ``--arm-acceleration``, else "bench"; the timing table keeps the rows at
    tolerance 1e-5),
    stamped with the command (without ``--write``/``--block``) and the commit."""
    from pathlib import Path

    from .doc_block import write_measured
    block = args.block or ("construction timing" if args.timing else
                           "acceleration limits" if args.arm_acceleration else "bench")
    write_measured(Path(args.write), block, table, "cbf-filter bench", argv)


def run_one(args, scene: str, method: str, progress: bool, single: bool = True,
            obstacles: str = "primitives", arm: str | None = None) -> dict | None:
    """One scene x method: run, print, plot; the JSON dict (None on bad input)."""
    from cbf_filter.core.paths import scene_path
    from cbf_filter.core.filter.safety_filter import FilterConfig
    from cbf_filter.planner.replan import ReplanConfig
    from .runner import ArmPlant, BenchRobot, FollowerConfig, TrialOptions, run_bench

    name = scene_path(scene).stem
    kw = dict(SCENE_FILTER_DEFAULTS.get(name, {}))
    kw.update(parse_set(args.set, FilterConfig))
    kw["method"] = method
    if args.samples is not None:
        kw["samples"] = args.samples
    if args.risk is not None:
        kw["risk"] = args.risk
    if args.rate is not None:
        kw["rate_hz"] = args.rate
    try:
        cfg = FilterConfig(**kw).validate()
        robot = BenchRobot(args.urdf, tuple(args.package_path), args.srdf,
                           args.collision_geometry)
        options = TrialOptions(args.start_perturbation, args.obstacle_perturbation,
                               time_limit=args.time_limit,
                               cloud=_cloud_options(args) if obstacles == "cloud" else None)
        out, results = run_bench(scene, cfg, args.trials, args.seed, robot_spec=robot,
                                 follower=FollowerConfig(replan=ReplanConfig(enabled=args.replan)),
                                 progress=progress,
                                 arm=ArmPlant(arm, args.filter_limits == "same")
                                 if arm is not None else None, options=options)
    except (ValueError, OSError) as exc:
        print(f"bench: {exc}", file=sys.stderr)
        return None
    s = out["summary"]
    print(f"{out['scene']} / {out['method']}: success {s['success_rate'] * 100:.0f}% "
          f"({sum(t['success'] for t in out['trials'])}/{len(out['trials'])}), collisions "
          f"{s['collision_rate'] * 100:.0f}%, min clearance {s['min_clearance_m'] * 1e3:.2f} mm, "
          f"tick median {s['tick_ms_median']:.2f} ms, p99 {s['tick_ms_p99']:.2f} ms, "
          f"constructed p99 {s['constructed_tick_ms_p99']:.2f} ms ({s['constructed_ticks']} "
          f"ticks, {s['kept_ticks']} kept the barrier); robot {out['robot_name']} "
          f"({out['collision_geometry']}), "
          f"load {s['load_s']:.2f} s" + (" [obstacles: cloud]" if obstacles == "cloud" else "")
          + (f"; arm acceleration {arm} (filter told: {args.filter_limits}), peak commanded "
             f"acceleration {s['peak_accel']:.2f} rad/s² ({s['peak_accel_ratio']:.2f} of the "
             f"limit), jerk {s['peak_jerk']:.0f} rad/s³" if arm is not None else ""))
    if obstacles == "cloud":
        from .suite import cloud_line
        print(cloud_line(out))
    for t in out["trials"] if single else []:
        ttg = "-" if t["time_to_goal_s"] is None else f"{t['time_to_goal_s']:.2f} s"
        print(f"  seed {t['seed']}: {'ok  ' if t['success'] else 'FAIL'} collided={t['collided']} "
              f"min {t['min_clearance_m'] * 1e3:7.2f} mm  goal {ttg:>8}  ticks {t['ticks']}  "
              f"fast {t['fast_path_share'] * 100:3.0f}%  fallbacks {t['fallbacks']}"
              + (f"  replans {t['replans']}" if args.replan else ""))
    if args.plot and single:
        from .plots import plot_trials
        plot_trials(results, out, args.plot)
    return out




def _jsonable(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


__all__ = ["main", "SCENE_FILTER_DEFAULTS"]
