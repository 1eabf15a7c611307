"""Constructed-tick CPU time and solves per build of construction settings, tick by tick.

``python -m cbf_filter.tools.bench.variants --scene window --variant slot_step=4
--variant initial_rows=16`` records the constructed ticks of the bench trials
(:func:`.paired.constructed_ticks`: the scene defaults of ``cbf-filter bench``,
method ``sampled_cbf``), then replays each of them on one filter per setting
in the same process (:func:`.paired.replay`: the order alternates, every tick
runs ``--reps`` times on each and its smallest CPU time is kept). A variant
sets fields of the active set's :class:`~cbf_filter.core.methods.construction.ConstructionConfig`
(``initial_rows``, ``slot_step``, ``max_rounds``, ...) or class attributes of
:class:`~cbf_filter.core.methods.registry.SampledCBF` (``rebuild_from``, ...), comma
separated. It prints, per scene and setting, the median, p99 and mean CPU
time, the mean builds per tick and solves per build, and how many commands
differ from the defaults' (and by how much): a setting that changes which rows
the active set loads may change the optimum within the solver's tolerance.
"""

from __future__ import annotations

import sys
from dataclasses import fields

import numpy as np

from ...core.methods import construction
from ...core.paths import scene_path
from . import SCENE_FILTER_DEFAULTS
from .paired import (SolveCounter, add_replay_args, constructed_ticks, kept_barrier,
                     load_average, make_filter, parse_replay_args, restore_kept)


def apply_variant(filt, variant: str) -> None:
    """Set ``name=value`` pairs (comma separated) on the filter's construction
    config, its method or its builder (class attributes such as
    ``prune_first_round``), and give it a new :class:`BarrierBuilder` for them."""
    method = filt.method
    cfg = method.builder.cfg
    names = {f.name: f for f in fields(cfg)}
    builder_attrs: dict = {}
    for item in (v for v in variant.split(",") if v):
        key, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"variants: {item!r}: expected NAME=VALUE")
        if key in names:
            setattr(cfg, key, _parse(text, getattr(cfg, key)))
        elif hasattr(method, key):
            setattr(method, key, _parse(text, getattr(method, key)))
        elif hasattr(construction.BarrierBuilder, key):
            builder_attrs[key] = _parse(text, getattr(construction.BarrierBuilder, key))
        else:
            raise SystemExit(f"variants: {key!r} is not a ConstructionConfig field nor an "
                             f"attribute of SampledCBF or BarrierBuilder")
    method.builder = construction.BarrierBuilder(method.builder.n, cfg)
    for key, value in builder_attrs.items():
        setattr(method.builder, key, value)


def _parse(text: str, like):
    """``text`` as a value of the type of ``like`` (``true``/``false`` for a bool)."""
    if isinstance(like, bool):
        if text.lower() not in ("true", "false"):
            raise SystemExit(f"variants: expected true or false, got {text!r}")
        return text.lower() == "true"
    return type(like)(text)


def replay_variants(ticks: list[tuple], filters: dict, reps: int) -> dict:
    """Each tick on every setting's filter ``reps`` times (the order alternating);
    per setting the smallest CPU times (ms), builds and solves, and the number
    and largest size of commands that differ from the first setting's."""
    import time
    names = list(filters)
    out = {k: {"ms": [], "differ": 0, "max_diff": 0.0} for k in names}
    with SolveCounter(construction) as count:
        for i, (q, u, t, last, trial) in enumerate(ticks):
            cmds: dict = {}
            best: dict = {}
            kept = {k: kept_barrier(filters[k][trial]) for k in names}
            for r in range(reps):
                for name in (names if (i + r) % 2 == 0 else names[::-1]):
                    f = filters[name][trial]
                    restore_kept(f, kept[name])
                    f.record_command(last, repeat=True)
                    c0 = time.thread_time()
                    res = f.step(q, u, t)
                    ms = (time.thread_time() - c0) * 1e3
                    best[name] = min(best.get(name, np.inf), ms)
                    cmds[name] = res.u
            for name in names:
                out[name]["ms"].append(best[name])
                d = float(np.max(np.abs(cmds[name] - cmds[names[0]])))
                out[name]["differ"] += d > 0.0
                out[name]["max_diff"] = max(out[name]["max_diff"], d)
    for name in names:
        builds, per_build = count.per_build([f.method.builder for f in filters[name]])
        out[name]["builds_per_tick"] = builds / max(1, len(ticks) * reps)
        out[name]["solves_per_build"] = per_build
    return out


HEADER = ["scene", "setting", "constructed ticks", "median (ms CPU)", "p99", "mean",
          "defaults / this (means)", "builds per tick", "solves per build", "commands differing",
          "largest difference (rad/s)"]


def main(argv: list[str] | None = None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m cbf_filter.tools.bench.variants",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="window,panda_block,ur5_block")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--variant", action="append", default=[], metavar="NAME=VALUE[,...]")
    add_replay_args(p, "variants")
    a = parse_replay_args(p, argv)
    print(f"load average {load_average()} at the start")
    rows: list[list[str]] = []
    for scene in [s for s in a.scene.split(",") if s]:
        kw = dict(SCENE_FILTER_DEFAULTS.get(scene_path(scene).stem, {}))
        kw["method"] = "sampled_cbf"
        ticks = constructed_ticks(scene, a.trials, a.seed, kw)
        seeds = range(a.seed, a.seed + a.trials)
        filters = {}
        for v in ["", *a.variant]:
            filters[v] = [make_filter("cbf_filter.core", scene, kw, s) for s in seeds]
            for f in filters[v]:
                apply_variant(f, v)
        res = replay_variants(ticks, filters, a.reps)
        base = np.mean(res[""]["ms"]) if ticks else np.nan
        for v, r in res.items():
            ms = np.array(r["ms"])
            if not ms.size:
                print(f"{scene}: no constructed tick")
                break
            print(f"{scene} [{v or 'defaults'}]: {ms.size} constructed ticks, CPU ms (min of "
                  f"{a.reps}) median {np.median(ms):.2f}, p99 {np.percentile(ms, 99):.2f}, mean "
                  f"{ms.mean():.3f} (defaults / this {base / ms.mean():.3f}); builds per tick "
                  f"{r['builds_per_tick']:.2f}, solves per build {r['solves_per_build']:.2f}; "
                  f"commands differing {r['differ']} (largest {r['max_diff']:.1e} rad/s)")
            rows.append([scene, v or "defaults", str(ms.size), f"{np.median(ms):.2f}",
                         f"{np.percentile(ms, 99):.2f}", f"{ms.mean():.3f}",
                         f"{base / ms.mean():.3f}", f"{r['builds_per_tick']:.2f}",
                         f"{r['solves_per_build']:.2f}", str(r["differ"]), f"{r['max_diff']:.1e}"])
    print(f"load average {load_average()} at the end")
    if a.write:
        from pathlib import Path

        from .doc_block import write_table
        write_table(Path(a.write), a.block, HEADER, rows, "cbf_filter.tools.bench.variants", argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
