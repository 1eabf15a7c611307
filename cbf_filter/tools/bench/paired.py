"""Constructed-tick CPU time of this tree's core against a reference commit's, tick by tick.

``python -m cbf_filter.tools.bench.paired --ref fcb0ef2 --scene window --trials 1``
runs the bench trials (:func:`.runner.run_bench`, the scene defaults of
``cbf-filter bench``, method ``sampled_cbf``) once with this tree, keeps the
inputs of every tick whose path is ``constructed`` (``q``, ``u_nom``, ``t``
and the last command, which the state prediction reads), then replays each
of those ticks on two filters in the same process: one from this tree's
``cbf_filter.core`` and one from the reference commit's (exported with
``git archive`` and imported under another package name; the core has only
relative imports). The two alternate which goes first, every tick is run
``--reps`` times on each and its smallest CPU time (``time.thread_time``) is
kept, so a drifting load on a shared machine cancels out of the comparison
far better than between two runs (``compare``), which is what a change of a
few per cent needs. It prints, per scene, the median, p99 and mean of both,
the builds per tick and Clarabel solves per build of each, and how many
commands differ bit for bit; ``--set FIELD=VALUE`` sets a ``FilterConfig``
field for both (``rate_hz=200``), ``--write FILE.md`` writes the table into
a measured block of the docs (:mod:`.doc_block`).

Each replayed tick is the recorded tick of this tree: where the reference
answers differently the closed loop would have diverged, and the figures
then compare the reference on this tree's states.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...core.paths import scene_path
from ...core.filter.safety_filter import FilterConfig, SafetyFilter
from ...core.obstacles.scene import load_scene
from . import SCENE_FILTER_DEFAULTS, parse_set
from .runner import robot_files, run_bench, trial_world


def export_core(commit: str, repo: Path, dest: Path, name: str = "refpkg") -> str:
    """``cbf_filter/core`` of ``commit`` unpacked as the package ``name.core``
    under ``dest`` (put ``dest`` on ``sys.path``); returns ``name + '.core'``."""
    archive = subprocess.run(["git", "-C", str(repo), "archive", commit, "cbf_filter/core"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    (dest / "cbf_filter").rename(dest / name)
    (dest / name / "__init__.py").write_text("")
    return f"{name}.core"


#: the core modules the bench uses: where they are (core/ by concept), and where a
#: reference commit from before that layout has them.
CORE_MODULES = {"robot": ("robot.model", "robot"), "scene": ("obstacles.scene", "scene"),
                "safety_filter": ("filter.safety_filter", "safety_filter"),
                "construction": ("methods.construction", "construction")}


def core_module(core: str, what: str):
    """The module ``what`` (a key of :data:`CORE_MODULES`) of the core package ``core``,
    in this layout or a reference commit's older one."""
    here, before = CORE_MODULES[what]
    try:
        return importlib.import_module(f"{core}.{here}")
    except ModuleNotFoundError:
        return importlib.import_module(f"{core}.{before}")


def constructed_ticks(scene: str, trials: int, seed: int, kw: dict) -> list[tuple]:
    """``(q, u_nom, t, last command, trial)`` of every constructed tick of the
    trials; ``trial`` counts the trials' filters in order (seed ``seed + trial``)."""
    ticks: list[tuple] = []
    step = SafetyFilter.step
    trial_of: dict[int, int] = {}  # id of each trial's filter -> its trial

    def recording(self, q, u_nom, t=0.0, *a, **k):
        last = self.last_command.copy()
        res = step(self, q, u_nom, t, *a, **k)
        if res.path == "constructed":
            trial = trial_of.setdefault(id(self), len(trial_of))
            ticks.append((np.array(q, float), np.array(u_nom, float), t, last, trial))
        return res

    SafetyFilter.step = recording
    try:
        run_bench(scene, FilterConfig(**kw).validate(), trials, seed, progress=False)
    finally:
        SafetyFilter.step = step
    return ticks


def make_filter(core: str, scene: str, kw: dict, seed: int = 0):
    """A ``SafetyFilter`` of the core package named ``core`` (e.g.
    ``cbf_filter.core``) for the bench's robot and trial ``seed``'s world:
    the scene perturbed as :func:`.runner.trial_world` perturbs it and the
    filter seeded as :func:`.runner.run_trial` seeds it (the ticks were
    recorded there; in the unperturbed scene many replay as fast ticks)."""
    sc = load_scene(scene_path(scene))
    path, srdf = robot_files(sc)
    rob, scn, sf = (core_module(core, m) for m in ("robot", "scene", "safety_filter"))
    robot = rob.Robot.from_file(path, srdf_path=srdf, joints=sc.joints or None, package_dirs=[],
                                collision_geometry="hull")
    world = trial_world(robot, sc, seed)[1].to_dict()
    world["name"] = sc.name
    return sf.SafetyFilter(robot, scn.scene_from_dict(world, source=sc.source),
                           sf.FilterConfig(**{**kw, "seed": int(seed)}).validate())


def kept_barrier(f):
    """The barrier ``f``'s method would offer its next tick (``reuse_barrier``;
    None for a method, or a reference core, that keeps none)."""
    return getattr(getattr(f.method, "keeper", None), "last", None)


def restore_kept(f, barrier) -> None:
    """Give ``f``'s method ``barrier`` to offer again: every repetition of a
    tick starts from what the first one had, not from the tick's own barrier."""
    keeper = getattr(f.method, "keeper", None)
    if keeper is not None:
        keeper.last = barrier


def replay(ticks: list[tuple], filters: dict, reps: int) -> tuple[dict, int]:
    """Each tick on every filter ``reps`` times, alternating the order; the
    smallest CPU time (ms) per tick and filter, and how many ticks' commands
    differ between the first two filters. ``filters[name][trial]`` is the
    filter of the tick's trial."""
    names = list(filters)
    best: dict[str, list[float]] = {k: [] for k in names}
    differing = 0
    for i, (q, u, t, last, trial) in enumerate(ticks):
        times: dict[str, list[float]] = {k: [] for k in names}
        cmds = {}
        kept = {k: kept_barrier(filters[k][trial]) for k in names}
        for r in range(reps):
            for name in (names if (i + r) % 2 == 0 else names[::-1]):
                f = filters[name][trial]
                restore_kept(f, kept[name])
                f.record_command(last)  # (the state prediction's input, as recorded; a reference tree's too)
                c0 = time.thread_time()
                cmds[name] = f.step(q, u, t).u
                times[name].append((time.thread_time() - c0) * 1e3)
        for name in names:
            best[name].append(min(times[name]))
        differing += not np.array_equal(cmds[names[0]], cmds[names[1]])
    return best, differing


#: The builder method one Clarabel solve goes through: ``solve_active``, named
#: ``_solve`` by a reference core from before it was public.
SOLVE_METHODS = ("solve_active", "_solve")


class SolveCounter:
    """Counts ``BarrierBuilder.build`` and solve calls (:data:`SOLVE_METHODS`)
    per builder while active, for the ``construction`` module of one core
    (this tree's or the reference's)."""

    def __init__(self, module) -> None:
        self.module = module
        self.builds: dict[int, int] = {}
        self.solves: dict[int, int] = {}

    def __enter__(self) -> "SolveCounter":
        B = self.module.BarrierBuilder
        self._solve_name = next(n for n in SOLVE_METHODS if hasattr(B, n))
        self._orig = B.build, getattr(B, self._solve_name)
        build, solve = self._orig

        def counted_build(b, *a, **k):
            self.builds[id(b)] = self.builds.get(id(b), 0) + 1
            return build(b, *a, **k)

        def counted_solve(b, *a, **k):
            self.solves[id(b)] = self.solves.get(id(b), 0) + 1
            return solve(b, *a, **k)

        B.build = counted_build
        setattr(B, self._solve_name, counted_solve)
        return self

    def __exit__(self, *exc) -> None:
        B = self.module.BarrierBuilder
        B.build = self._orig[0]
        setattr(B, self._solve_name, self._orig[1])

    def per_build(self, builders: list) -> tuple[int, float]:
        """Builds of the given builders, and their solves per build."""
        builds = sum(self.builds.get(id(b), 0) for b in builders)
        return builds, sum(self.solves.get(id(b), 0) for b in builders) / max(1, builds)


def paired_parser(module: str, doc: str, scenes: str) -> argparse.ArgumentParser:
    """The options both paired benches take: ``--ref``, ``--scene`` (default
    ``scenes``) and ``--seed``; ``python -m <module>``, described by ``doc``'s
    first paragraph."""
    p = argparse.ArgumentParser(prog=f"python -m {module}", description=doc.split("\n\n")[0])
    p.add_argument("--ref", required=True, help="reference commit")
    p.add_argument("--scene", default=scenes)
    p.add_argument("--seed", type=int, default=0)
    return p


def add_replay_args(p: argparse.ArgumentParser, block: str) -> None:
    """The replay options the paired benches share: ``--trials``, ``--reps``
    (runs of each tick, the smallest kept), ``--write FILE.md`` and ``--block``
    (default ``block``), the table written by :mod:`.doc_block`."""
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--reps", type=int, default=2, help="runs of each tick (the smallest kept)")
    p.add_argument("--write", default=None, metavar="FILE.md",
                   help="also write the table into FILE.md's block --block (doc_block)")
    p.add_argument("--block", default=block, help=f"the block's name (default {block})")


def parse_replay_args(p: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``p``'s arguments; a usage error unless ``--reps`` and ``--trials`` are >= 1."""
    a = p.parse_args(argv)
    if a.reps < 1 or a.trials < 1:
        p.error("--reps and --trials must be >= 1")
    return a


def load_average() -> str:
    """The 1-minute load average, for the lines that open and close a run."""
    return f"{os.getloadavg()[0]:.2f}"


def paired_scene(scene: str, ref_core: str, a: argparse.Namespace) -> list[str] | None:
    """Replay one scene's constructed ticks on both cores; print its line and
    return its table row (None: no constructed tick)."""
    kw = dict(SCENE_FILTER_DEFAULTS.get(scene_path(scene).stem, {}))
    kw.update(parse_set(a.set, FilterConfig))
    kw["method"] = "sampled_cbf"
    ticks = constructed_ticks(scene, a.trials, a.seed, kw)
    here_core = __package__.rsplit(".", 2)[0] + ".core"
    seeds = range(a.seed, a.seed + a.trials)
    filters = {"ref": [make_filter(ref_core, scene, kw, s) for s in seeds],
               "current": [make_filter(here_core, scene, kw, s) for s in seeds]}
    counters = [SolveCounter(core_module(c, "construction")) for c in (ref_core, here_core)]
    with counters[0], counters[1]:
        best, differing = replay(ticks, filters, a.reps)
    o, n = np.array(best["ref"]), np.array(best["current"])
    if not o.size:
        print(f"{scene}: no constructed tick")
        return None
    (bo, so), (bn, sn) = (c.per_build([f.method.builder for f in filters[k]])
                          for c, k in zip(counters, ("ref", "current")))
    reps = max(1, len(ticks) * a.reps)
    print(f"{scene}: {o.size} constructed ticks, commands differing {differing}; CPU ms "
          f"(min of {a.reps}) ref -> current: median {np.median(o):.2f} -> {np.median(n):.2f}, "
          f"p99 {np.percentile(o, 99):.2f} -> {np.percentile(n, 99):.2f}, mean "
          f"{o.mean():.2f} -> {n.mean():.2f} (ratio of means {o.mean() / n.mean():.3f}, of p99 "
          f"{np.percentile(o, 99) / np.percentile(n, 99):.3f}); builds per tick "
          f"{bo / reps:.2f} -> {bn / reps:.2f}, solves per build {so:.2f} -> {sn:.2f}")
    f2 = "{:.2f}".format
    return [scene, str(o.size), f"{f2(np.median(o))} → {f2(np.median(n))}",
            f"{f2(np.percentile(o, 99))} → {f2(np.percentile(n, 99))}",
            f"{f2(o.mean())} → {f2(n.mean())}", f"{o.mean() / n.mean():.3f}",
            f"{np.percentile(o, 99) / np.percentile(n, 99):.3f}",
            f"{bo / reps:.2f} → {bn / reps:.2f}", f"{so:.2f} → {sn:.2f}", str(differing)]


TABLE_HEADER = ["scene", "constructed ticks", "median (ms CPU) ref → this", "p99", "mean",
                "ratio of means", "ratio of p99", "builds per tick", "solves per build",
                "commands differing"]


def main(argv: list[str] | None = None) -> int:
    p = paired_parser("cbf_filter.tools.bench.paired", __doc__, "window,panda_block,ur5_block")
    add_replay_args(p, "paired")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a FilterConfig field for both cores (e.g. rate_hz=200; repeatable)")
    a = parse_replay_args(p, argv)
    here = Path(__file__).resolve().parents[3]
    rows = []
    with tempfile.TemporaryDirectory(prefix="cbf_paired_") as tmp:
        ref_core = export_core(a.ref, here, Path(tmp))
        sys.path.insert(0, tmp)
        print(f"load average {load_average()} at the start")
        for scene in [s for s in a.scene.split(",") if s]:
            row = paired_scene(scene, ref_core, a)
            if row is not None:
                rows.append(row)
        print(f"load average {load_average()} at the end")
    if a.write:
        from .doc_block import write_table
        write_table(Path(a.write), a.block, TABLE_HEADER, rows, "cbf_filter.tools.bench.paired",
                    argv, f" (reference `{a.ref}`)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
