"""Tick times of this tree against a reference commit, measured in one run.

``python -m cbf_filter.tools.bench.compare --ref 99ae4d8 --scene window,panda_block,ur5_block
--trials 4`` exports the reference commit with ``git archive`` (no network, no
worktree), then runs the same closed-loop trials (:func:`.runner.run_bench`,
same seeds, same scene defaults) on each source tree, each run in a
subprocess of its own whose ``PYTHONPATH`` starts with that tree. The order of
the two trees alternates (``ref, cur`` for one scene or round, ``cur, ref`` for
the next) so that a drifting machine load does not favour one side;
``--rounds R`` repeats every scene R times per tree and reports each figure's
median over the rounds. It prints,
per scene and tree, the constructed-tick median / p99 and the whole-tick
median / p99 (ms), success and collisions, and the reference-over-current
ratios, in wall time and again in the tick's CPU time (``time.thread_time``
around ``SafetyFilter.step``, the same in both trees): on a machine shared
with other work the wall time's tail is mostly the neighbours' preemption.

The worker uses only what both trees have (``run_bench``,
``SCENE_FILTER_DEFAULTS``, ``FilterConfig``, ``TrialResult.constructed_ms``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Run inside the subprocess (``python -c``), on whichever tree comes first on sys.path.
_WORKER = r"""
import json, sys, time
import numpy as np
import cbf_filter
from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS, parse_set
from cbf_filter.tools.bench.runner import run_bench
from cbf_filter.core.paths import scene_path
from cbf_filter.core.filter.safety_filter import FilterConfig
scene, method, trials, seed, sets = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5:]
kw = dict(SCENE_FILTER_DEFAULTS.get(scene_path(scene).stem, {}))
kw.update(parse_set(sets, FilterConfig))
kw["method"] = method
# The tick's CPU time too (this thread's, time.thread_time): what a busy
# neighbour on the same cores adds to the wall time stays out of it.
from cbf_filter.core.filter.safety_filter import SafetyFilter
cpu_all, cpu_built, _step = [], [], SafetyFilter.step
def _timed(self, *a, **k):
    c0 = time.thread_time()
    r = _step(self, *a, **k)
    ms = (time.thread_time() - c0) * 1e3
    cpu_all.append(ms)
    if r.path == "constructed":
        cpu_built.append(ms)
    return r
SafetyFilter.step = _timed
out, results = run_bench(scene, FilterConfig(**kw).validate(), trials, seed, progress=False)
built = [t for r in results for t in r.constructed_ms]
print(json.dumps({"tree": cbf_filter.__file__, "summary": out["summary"], "built": built,
                  "cpu_all": cpu_all, "cpu_built": cpu_built,
                  "success": sum(r.success for r in results),
                  "collided": sum(r.collided for r in results), "trials": len(results)}))
"""


def export_commit(commit: str, repo: Path, dest: Path) -> Path:
    """``git archive commit`` of ``repo`` unpacked into ``dest`` (the source tree)."""
    dest.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(repo), "archive", commit], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def run_tree(tree: Path, scene: str, method: str, trials: int, seed: int,
             sets: list[str]) -> dict:
    """One scene's trials on one source tree, in a fresh interpreter."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(v, "1")
    proc = subprocess.run([sys.executable, "-c", _WORKER, scene, method, str(trials), str(seed),
                           *sets], cwd=str(tree), env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compare: {scene} on {tree} failed:\n{proc.stderr[-2000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    if not Path(res["tree"]).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"compare: the worker imported {res['tree']}, not the tree {tree}")
    return res


def figures(res: dict) -> dict:
    """Constructed-tick median / p99 and whole-tick median / p99 (ms)."""
    b = np.asarray(res["built"], float)
    s = res["summary"]
    out = {"built_median": _q(b, 50), "built_p99": _q(b, 99),
           "built_n": int(b.size), "tick_median": s["tick_ms_median"], "tick_p99": s["tick_ms_p99"],
           "ok": f"{res['success']}/{res['trials']}", "coll": f"{res['collided']}/{res['trials']}",
           "min_mm": s["min_clearance_m"] * 1e3}
    # CPU time of the tick (thread_time), when the worker measured it.
    cb, ca = (np.asarray(res.get(k, []), float) for k in ("cpu_built", "cpu_all"))
    out.update({"cpu_built_median": _q(cb, 50), "cpu_built_p99": _q(cb, 99),
                "cpu_tick_median": _q(ca, 50), "cpu_tick_p99": _q(ca, 99)})
    return out


def _q(x: np.ndarray, pct: float) -> float:
    return float(np.percentile(x, pct)) if x.size else math.nan


#: The figures reported (and given as a median over rounds): wall, then CPU time.
FIGURES = ("built_median", "built_p99", "tick_median", "tick_p99",
           "cpu_built_median", "cpu_built_p99", "cpu_tick_median", "cpu_tick_p99")


def median_figures(runs: list[dict]) -> dict:
    """Each numeric figure's median over repeated runs of the same trials
    (outcomes are the same in every run: the first run's are kept)."""
    out = dict(runs[0])
    for k in FIGURES:
        out[k] = float(np.median([r.get(k, math.nan) for r in runs]))
    out["rounds"] = len(runs)
    return out


def format_rows(rows: list[tuple[str, str, dict]], clock: str = "wall") -> str:
    """The table of figures; ``clock='cpu'``: the CPU-time figures."""
    c = "cpu_" if clock == "cpu" else ""
    head = (f"| scene | tree | constructed median (ms, {clock}) | constructed p99 | constructed ticks | "
            f"whole median ({clock}) | whole p99 | success | collisions | min clearance (mm) |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    for scene, tree, f in rows:
        out.append(f"| {scene} | {tree} | {f.get(c + 'built_median', math.nan):.2f} | "
                   f"{f.get(c + 'built_p99', math.nan):.2f} | {f['built_n']} | "
                   f"{f.get(c + 'tick_median', math.nan):.3f} | {f.get(c + 'tick_p99', math.nan):.2f} | "
                   f"{f['ok']} | {f['coll']} | {f['min_mm']:.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cbf_filter.tools.bench.compare",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--ref", default="99ae4d8", help="reference commit (default 99ae4d8)")
    p.add_argument("--ref-tree", help="an existing source tree of the reference instead")
    p.add_argument("--scene", default="window,panda_block,ur5_block")
    p.add_argument("--method", default="sampled_cbf")
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="FilterConfig override for both trees")
    p.add_argument("--rounds", type=int, default=1,
                   help="run every scene this many times per tree (alternating) and report "
                        "each figure's median over the rounds (a loaded machine's spread)")
    p.add_argument("--json", help="write the figures to this file")
    a = p.parse_args(argv)
    # SIGTERM as an exception, so that subprocess.run ends the running worker too.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(SystemExit(143)))
    here = Path(__file__).resolve().parents[3]
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="cbf_ref_") as tmp:
        ref = Path(a.ref_tree) if a.ref_tree else export_commit(a.ref, here, Path(tmp) / "ref")
        rows, ratios = [], []
        from tqdm import tqdm
        scenes = [s for s in a.scene.split(",") if s]
        bar = tqdm(total=2 * len(scenes) * a.rounds, desc="compare", unit="run", leave=False)
        for i, scene in enumerate(scenes):
            order = [("ref", ref), ("current", here)]
            runs: dict[str, list] = {"ref": [], "current": []}
            for k in range(a.rounds):
                for name, tree in (order if (i + k) % 2 == 0 else order[::-1]):
                    runs[name].append(figures(run_tree(tree, scene, a.method, a.trials, a.seed,
                                                       a.set)))
                    bar.update()
            got = {name: median_figures(r) for name, r in runs.items()}
            rows += [(scene, f"ref {a.ref if not a.ref_tree else ref}", got["ref"]),
                     (scene, "current", got["current"])]
            ratios.append((scene, *(got["ref"][k] / got["current"][k] for k in FIGURES)))
        bar.close()
    load1 = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPUs, load average {load0[0]:.2f} at the start, "
          f"{load1[0]:.2f} at the end (1 min)")
    print(format_rows(rows))
    print()
    print(format_rows(rows, "cpu"))
    print()
    print("| scene | ref / current: constructed median | constructed p99 | whole median | "
          "whole p99 | CPU: constructed median | constructed p99 | whole median | whole p99 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scene, *r in ratios:
        print(f"| {scene} | " + " | ".join(f"{x:.2f}" for x in r) + " |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"ref": a.ref, "load": [load0, load1], "trials": a.trials,
                       "rows": [{"scene": sc, "tree": t, **fig} for sc, t, fig in rows]}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
