"""``refilter``: what ran (from the bag's run_info, or the options), then
:func:`~.refilter_run.refilter_run` over the tick records or
:func:`~.refilter.refilter` without them, and the summary."""
from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Sequence

from .common import PROGRESS_THRESHOLD, REFILTERED_TOPIC_SUFFIX, BagError, resolve_topic
from .plots import plot_report
from .reader import Bag
from .refilter import RefilterOutput, ReplayTopics, refilter
from .refilter_run import RecordedRun, refilter_run
from .run import load_run, robot_from_run, scene_from_run
from .writer import BagWriter

#: ``--<option>-topic``, the run_info's role of that topic, and its default.
TOPIC_ROLES = (("joint-states", "state", "/joint_states"),
               ("nominal", "nominal", "/filter_node/nominal_command"),
               ("filtered", "filtered_command", "/filter_node/filtered_command"),
               ("status", "status", "/filter_node/status"),
               ("obstacles", "obstacles", "/obstacles"),
               ("tick", "tick_input", "/filter_node/tick_input"))


@dataclass
class RefilterOptions:
    """``cbf-filter refilter``'s options (see its ``--help``); a topic left None
    is the bag's (its run_info), else the default of :data:`TOPIC_ROLES`."""

    bag: str
    method: str | None = None
    kappa: float | None = None
    scene: str | None = None
    set: list[str] = field(default_factory=list)  # NAME=VALUE FilterConfig fields
    urdf: str | None = None
    srdf: str | None = None
    package_path: list[str] = field(default_factory=list)
    out: str | None = None
    report: str | None = None
    tolerance: float = 1e-6
    check: bool = False
    allow_truncated: bool = False
    joint_states_topic: str | None = None
    nominal_topic: str | None = None
    filtered_topic: str | None = None
    status_topic: str | None = None
    obstacles_topic: str | None = None
    tick_topic: str | None = None


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``--set`` as FilterConfig fields (:func:`cbf_filter.tools.cli.parse_set`)."""
    from cbf_filter.core.filter.safety_filter import FilterConfig
    from cbf_filter.tools.cli import parse_set

    try:
        return parse_set(items, FilterConfig)
    except ValueError as exc:
        raise BagError(str(exc)) from None


def _topic_roles(opt: RefilterOptions, run) -> dict[str, str]:
    """Each role's topic: the option, else the run's, else the default."""
    topic = {}
    for name, role, default in TOPIC_ROLES:
        given = getattr(opt, f"{name.replace('-', '_')}_topic")
        topic[role] = resolve_topic(given) if given else (
            run.topic(role) if run and run.topic(role) else default)
    return topic


def _changes(opt: RefilterOptions) -> dict[str, Any]:
    """The filter parameters the options override (--set, --method, --kappa)."""
    changes = _parse_set(opt.set)
    if opt.method is not None:
        changes["method"] = opt.method
    if opt.kappa is not None:
        changes["kappa"] = opt.kappa
    return changes


#: FilterConfig fields added with a default that changes what a tick does,
#: and the value in force before they existed.
LEGACY_DEFAULTS: dict[str, object] = {"reuse_barrier": False}


def _run_configs(run, early: list[str]) -> dict[int, dict]:
    """The run's filter configurations by version, without parameters unknown here."""
    from cbf_filter.core.filter.safety_filter import FilterConfig
    known = {f.name for f in fields(FilterConfig)}
    configs = {}
    if run is not None:
        for v, cfg in run.configs().items():
            unknown = sorted(set(cfg) - known)
            if unknown:
                early.append(f"the bag's filter parameters {', '.join(unknown)} are unknown "
                             "here: ignored")
            # A field the recording predates ran as it did then, not as today's default.
            configs[v] = {**LEGACY_DEFAULTS, **{k: x for k, x in cfg.items() if k in known}}
    return configs


def _scene_and_robot(opt: RefilterOptions, run, early: list[str]):
    """The scene (the option's, else the run's, else none), its name, and the
    robot (the robot options, else the one the node loaded)."""
    from cbf_filter.core.paths import scene_path
    from cbf_filter.core.obstacles.scene import Scene, load_scene

    from ..robot_args import RobotFiles
    try:
        if opt.scene:
            scene, scene_name = load_scene(scene_path(opt.scene)), opt.scene
        elif run is not None:
            scene = scene_from_run(run.first)
            scene_name = scene.name or run.first["scene"].get("file") or "(none)"
        else:
            scene, scene_name = Scene(), "(none)"
            early.append("no --scene: refiltering without static obstacles (give the scene "
                         "the node ran with)")
    except (ValueError, OSError) as exc:
        raise BagError(f"scene: {exc}") from None
    try:
        # Robot options win; else the robot the node loaded (from the bag).
        if opt.urdf or opt.srdf or run is None:
            robot = RobotFiles.from_args(opt).load(scene)
        else:
            robot = robot_from_run(run.first, opt.package_path)
    except (ValueError, OSError) as exc:
        raise BagError(f"robot: {exc}") from None
    return scene, scene_name, robot


def _source_notes(bag: Bag, run, tick_topic: str | None, topic: dict[str, str],
                  early: list[str]) -> None:
    """What the bag lacks (run_info, tick records) and what that means."""
    no_run = ("no run_info of a filter node (robot, scene, parameters, topic roles)")
    no_ticks = f"no tick records ({topic['tick_input']})"
    by_time = "ticks are paired with the inputs by log time and may not reproduce exactly"
    if run is None and tick_topic is None:
        early.append(f"{bag.path.name} has {no_run} and {no_ticks}: using the options and "
                     f"their defaults; {by_time}")
    elif tick_topic is None:
        early.append(f"{bag.path.name} has {no_ticks}: {by_time} (robot, scene, parameters "
                     "and topics from its run_info)")
    elif run is None:
        early.append(f"{bag.path.name} has {no_run}: using the options and their defaults; "
                     "every tick is re-run from its record")
    if tick_topic is None and run is not None and run.topic("cloud"):
        early.append(f"the run had a cloud_topic ({run.topic('cloud')}); without tick records "
                     "its clouds are not replayed: the ticks that used one will differ")


def refilter_bag(opt: RefilterOptions) -> int:
    """Refilter the bag and print the comparison; 1 if ``opt.check`` and some
    tick differs beyond the tolerance, else 0."""
    bag = Bag(opt.bag)
    bag.require_complete(opt.allow_truncated)
    if opt.out is not None and Path(opt.out).resolve() == bag.path.resolve():
        raise BagError("--out must differ from the input bag")
    topics = bag.topics()  # validates the whole index before the slow imports

    from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter

    early: list[str] = []
    run = load_run(bag, early)
    topic = _topic_roles(opt, run)
    ticks = topics.get(topic["tick_input"])
    tick_topic = topic["tick_input"] if ticks and ticks.count else None
    changes = _changes(opt)
    configs = _run_configs(run, early)
    try:
        config = FilterConfig(**{**(configs[run.first["version"]] if run else {}),
                                 **changes}).validate()
    except ValueError as exc:
        raise BagError(f"filter parameter {exc}") from None
    scene, scene_name, robot = _scene_and_robot(opt, run, early)
    _source_notes(bag, run, tick_topic, topic, early)
    for w in early:
        print(f"warning: {w}", file=sys.stderr)
    filt = SafetyFilter(robot, scene, config)
    res, out_path = _refilter_to(opt, bag, filt, run, topic, tick_topic, configs, changes)
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if len(res.times) == 0:
        raise BagError(f"{bag.path}: no filtered command after both a joint state and a "
                       "nominal command")
    c = config
    print(f"refilter {bag.path}: method {c.method}, kappa {c.kappa:g} 1/s, rate {c.rate_hz:g} Hz, "
          f"scene {scene_name} ({len(filt.scene) if filt.scene else 0} obstacles at the end)")
    if run is not None:
        given = [k for k in ("urdf", "scene") if getattr(opt, k)] + sorted(changes)
        print(f"what ran:         from the bag's {run.source} (node {run.first['node']}, robot "
              f"{run.first['robot'].get('name', '?')}, {len(run.infos)} configuration "
              f"version{'s' if len(run.infos) != 1 else ''})"
              + (f"; overridden: {', '.join(given)}" if given else ""))
    _print_comparison(res, tick_topic is not None)
    if opt.report:
        T = len(res.times)
        plot_report(res, opt.report, f"{bag.path.name}: recorded vs refiltered ({c.method}, "
                    f"kappa {c.kappa:g}); {res.beyond}/{T} ticks beyond {res.tolerance:g} rad/s")
        print(f"report:           {opt.report}")
    if out_path is not None:
        print(f"refiltered bag:   {out_path} "
              f"(topic {topic['filtered_command'] + REFILTERED_TOPIC_SUFFIX})")
    return 1 if opt.check and res.beyond else 0


def _refilter_to(opt: RefilterOptions, bag: Bag, filt, run, topic: dict[str, str],
                 tick_topic: str | None, configs: dict[int, dict], changes: dict[str, Any]):
    """The refilter result (from the tick records if there are any, else by
    log time) and the refiltered bag's path (None without --out; removed if
    the refilter fails)."""
    writer = BagWriter(opt.out) if opt.out else None
    out = RefilterOutput(writer, topic["filtered_command"] + REFILTERED_TOPIC_SUFFIX) \
        if writer is not None else None
    ok = False
    max_obstacles = int(run.first["parameters"].get("max_obstacles", 256)) if run else 256
    progress = bag.message_count() > PROGRESS_THRESHOLD
    topics = ReplayTopics(filtered=topic["filtered_command"], state=topic["state"],
                          nominal=topic["nominal"], status=topic["status"],
                          obstacles=topic["obstacles"], tick_input=tick_topic or "",
                          cloud=run.topic("cloud") if run else None)
    try:
        if tick_topic is not None:
            ran = RecordedRun(configs, run.first["version"] if run else 0,
                              run.first["parameters"] if run else None, changes)
            res = refilter_run(bag, filt, topics, ran, max_obstacles=max_obstacles,
                               tolerance=opt.tolerance, out=out, progress=progress)
        else:
            res = refilter(bag, filt, topics, tolerance=opt.tolerance, out=out,
                           progress=progress, max_obstacles=max_obstacles)
        ok = True
    finally:
        if writer is not None:
            writer.close()
            if not ok:
                writer.path.unlink(missing_ok=True)
    return res, writer.path if writer is not None else None


def _print_comparison(res, from_records: bool) -> None:
    """The ticks compared, the checks and the differences."""
    T = len(res.times)
    d = res.diff
    tick, joint = divmod(int(d.argmax()), d.shape[1])
    held = int(res.held.sum())
    if from_records:
        print(f"ticks compared:   {T} of {T} tick records ({held} held at zero by the node for "
              f"stale/invalid input, re-run as zero); not compared: "
              f"{'; '.join(res.uncompared) or 'none'}")
    else:
        print(f"ticks compared:   {T} ({held} held at zero by the node for stale/invalid input; "
              f"{res.skipped} not compared: before both inputs or without status)")
    for note in res.checks:
        print(f"check:            {note}")
    print(f"max |diff|:       {d.max():.3e} rad/s ({res.joint_names[joint]} at "
          f"t = {res.times[tick]:.3f} s)")
    print(f"mean |diff|:      {d.mean():.3e} rad/s")
    print(f"beyond tolerance: {res.beyond} of {T} ticks (tolerance {res.tolerance:g} rad/s)")
