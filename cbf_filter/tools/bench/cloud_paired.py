"""Cloud and primitive tick CPU time of this tree's core against a reference commit's, tick by tick.

``python -m cbf_filter.tools.bench.cloud_paired --ref ef952cc --scene box_in_path --passes 2``
runs one bench trial of the scene with ``--obstacles cloud`` and one with its
primitives (this tree, ``sampled_cbf``, the bench's scene defaults), keeping
every tick's inputs and every accepted cloud (its voxel cells), then replays
both tick sequences on four filters in one process: this tree's core and the
reference's (:func:`.paired.export_core`) × cloud and primitives. Each
filter sees its ticks in the recorded order (its per-configuration caches
behave as in the bench); a tick that received a new cloud includes
``set_cloud`` in its time, as the bench's tick does (the clearance structure
is built outside the time: the monitor's work). The trees alternate which
goes first, the whole replay runs ``--passes`` times and each tick keeps its
smallest CPU time (``time.thread_time``): a drifting load on a shared machine
then cancels out far better than between two bench runs. Prints the medians,
p99s, the cloud / primitives ratios per tree and how many cloud ticks'
commands differ between the trees (0 for a change meant to be exact).
Then, for this tree, the same figures by the path each tick took (its share
of the ticks and its median): whether a ratio comes from the cost of each
kind of tick or from how many ticks take the costly paths.
"""

from __future__ import annotations

import importlib
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ...core.distance.cloud_monitor import CloudMonitor
from ...core.paths import scene_path
from ...core.filter.safety_filter import FilterConfig, SafetyFilter
from ...core.obstacles.scene import load_scene
from . import SCENE_FILTER_DEFAULTS
from .cloud import CloudOptions
from .paired import export_core, load_average, paired_parser
from .runner import TrialOptions, robot_files, run_bench


def record(scene: str, kw: dict, seed: int, cloud: bool) -> list[tuple]:
    """One trial's ticks ``(new cloud or None, speed, q, u_nom, t, last command)`` (this tree)."""
    events: list[tuple] = []
    compact_of: dict = {}
    step, set_cloud, snapshot_of = SafetyFilter.step, SafetyFilter.set_cloud, CloudMonitor.snapshot_of

    def snap_rec(self, compact):
        s = snapshot_of(self, compact)
        compact_of[id(s)] = (compact, s)  # (s kept: its id stays its own)
        return s

    def set_rec(self, snap, v=0.0):
        events.append(("cloud", compact_of[id(snap)][0], v))
        return set_cloud(self, snap, v)

    def step_rec(self, q, u, t=0.0, *a, **k):
        events.append(("step", np.array(q, float), np.array(u, float), t, self.last_command.copy()))
        return step(self, q, u, t, *a, **k)

    SafetyFilter.step, SafetyFilter.set_cloud, CloudMonitor.snapshot_of = step_rec, set_rec, snap_rec
    try:
        run_bench(scene, FilterConfig(**kw).validate(), 1, seed, progress=False,
                  options=TrialOptions(cloud=CloudOptions() if cloud else None))
    finally:
        SafetyFilter.step, SafetyFilter.set_cloud, CloudMonitor.snapshot_of = step, set_cloud, snapshot_of
    ticks, pending = [], None
    for e in events:
        if e[0] == "cloud":
            pending = e
            continue
        ticks.append((pending[1], pending[2]) + e[1:] if pending else (None, 0.0) + e[1:])
        pending = None
    return ticks


def make(core: str, scene: str, kw: dict, seed: int, cloud: bool):
    """A filter of the core package ``core`` as the bench builds it, and (cloud)
    a function turning a recorded cloud into that core's snapshot."""
    sc = load_scene(scene_path(scene))
    path, srdf = robot_files(sc)
    rob, scn, sf = (importlib.import_module(f"{core}.{m}") for m in ("robot", "scene", "safety_filter"))
    robot = rob.Robot.from_file(path, srdf_path=srdf, joints=sc.joints or None, package_dirs=[],
                                collision_geometry="hull")
    cfg = replace(sf.FilterConfig(**kw).validate(), seed=seed)
    f = sf.SafetyFilter(robot, None if cloud else scn.load_scene(scene_path(scene)), cfg)
    if not cloud:
        return f, None
    pairs, clr, mon = (importlib.import_module(f"{core}.cloud.{m}")
                       for m in ("pairs", "clearance", "monitor"))
    bodies = pairs.arm_bodies_for(robot)

    def snapshot(c):
        k = clr.KDTreeClearance(bodies)
        k.set_cloud(c.cloud)
        return mon.CloudSnapshot(k, c.stamp, c.q, len(c.cloud.keys), c.arm_voxels, c.times_ms,
                                 c.hidden_within, *(  # (a reference core from before
                                     # pairs_for builds the pairs in set_cloud, in the tick)
                                     [mon.pairs_for(k)] if hasattr(mon, "pairs_for") else []))
    return f, snapshot


def path_label(res) -> str:
    """What a tick did: its path, the fast path split by what cleared it."""
    if res.path == "fast":
        return "fast (bound)" if res.reason.startswith("ball clear") else "fast (samples)"
    return res.path


def one_pass(runs: dict, filters: dict, p: int, labels: dict | None = None) -> tuple[dict, int]:
    """Every tick once on every filter; CPU ms per (tree, kind) and the cloud
    ticks whose commands differ between the two trees. ``labels`` gets each
    tick's :func:`path_label` per (tree, kind)."""
    trees = sorted({n for n, _ in filters})
    times: dict = {key: [] for key in filters}
    M = max(len(t) for t in runs.values())
    differing = 0
    for i in range(M):
        for kind, ticks in runs.items():
            j = i * len(ticks) // M
            if i and (i - 1) * len(ticks) // M == j:
                continue
            comp, v, q, u, t, last = ticks[j]
            cmds = []
            for n in trees if (i + p) % 2 == 0 else trees[::-1]:
                f, snapshot = filters[n, kind]
                snap = snapshot(comp) if comp is not None else None
                f.record_command(last, repeat=True)
                c0 = time.thread_time()
                if snap is not None:
                    f.set_cloud(snap, v)
                res = f.zero("waiting") if kind == "cloud" and f.cloud is None else f.step(q, u, t)
                times[n, kind].append((time.thread_time() - c0) * 1e3)
                if labels is not None:
                    labels.setdefault((n, kind), []).append(path_label(res))
                cmds.append(res.u)
            differing += kind == "cloud" and not np.array_equal(cmds[0], cmds[1])
    return times, differing


def main(argv: list[str] | None = None) -> int:
    p = paired_parser("cbf_filter.tools.bench.cloud_paired", __doc__, "box_in_path,person_crossing")
    p.add_argument("--passes", type=int, default=2, help="replays (the smallest time per tick kept)")
    a = p.parse_args(argv)
    here = Path(__file__).resolve().parents[3]
    with tempfile.TemporaryDirectory(prefix="cbf_cloud_paired_") as tmp:
        cores = {"ref": export_core(a.ref, here, Path(tmp)), "current": "cbf_filter.core"}
        sys.path.insert(0, tmp)
        for scene in [s for s in a.scene.split(",") if s]:
            kw = dict(SCENE_FILTER_DEFAULTS.get(scene_path(scene).stem, {}), method="sampled_cbf")
            runs = {kind: record(scene, kw, a.seed, kind == "cloud") for kind in ("cloud", "prim")}
            print(f"{scene}: {len(runs['cloud'])} cloud ticks, {len(runs['prim'])} primitive "
                  f"ticks; load average {load_average()} at the start")
            best: dict = {}
            labels: dict = {}
            differing = 0
            for k in range(a.passes):
                filters = {(n, kind): make(c, scene, kw, a.seed, kind == "cloud")
                           for n, c in cores.items() for kind in runs}
                times, d = one_pass(runs, filters, k, labels if k == 0 else None)
                differing += d
                for key, v in times.items():
                    best[key] = np.minimum(best[key], v) if key in best else np.array(v)
            print(f"  cloud ticks whose commands differ between the trees: {differing}")
            for n in cores:
                c, r = best[n, "cloud"], best[n, "prim"]
                print(f"  {n:8s} cloud CPU median {np.median(c):.3f} p99 {np.percentile(c, 99):.2f} ms"
                      f" | primitives median {np.median(r):.3f} p99 {np.percentile(r, 99):.2f} ms"
                      f" | ratio median {np.median(c) / np.median(r):.2f}"
                      f" p99 {np.percentile(c, 99) / np.percentile(r, 99):.2f}")
            print_by_path(best, labels)
            print(f"  load average {load_average()} at the end")
    return 0


def print_by_path(best: dict, labels: dict, tree: str = "current") -> None:
    """This tree's cloud and primitive ticks by path: share of the ticks and CPU median."""
    print(f"  {tree} by path: share of ticks, CPU median (ms) | cloud | primitives | ratio")
    kinds = ("cloud", "prim")
    lab = {k: np.array(labels[tree, k]) for k in kinds}
    for path in sorted(set(lab["cloud"]) | set(lab["prim"])):
        cells, med = [], []
        for k in kinds:
            t = best[tree, k][lab[k] == path]
            med.append(float(np.median(t)) if t.size else float("nan"))
            cells.append(f"{100 * t.size / len(lab[k]):5.1f} % {med[-1]:7.3f}" if t.size else
                         f"{'-':>15s}")
        ratio = med[0] / med[1] if all(np.isfinite(med)) else float("nan")
        print(f"    {path:16s} | {cells[0]} | {cells[1]} | {ratio:5.2f}")


if __name__ == "__main__":
    sys.exit(main())
