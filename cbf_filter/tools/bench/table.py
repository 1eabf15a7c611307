"""The README's results table, written from the JSON files of ``cbf-filter bench``.

``cbf-filter bench-table OUT.json [OUT.json ...] [--write README.md] [--block results]``
reads the files that ``cbf-filter bench --json`` wrote (one run or a list of
runs each), makes one row per robot and scene, and prints the table; with
``--write`` it replaces the block ``<!-- BEGIN measured: results -->`` of the
file (:mod:`.doc_block`). The stamp under the table names the command that
wrote it and, for each file, the commit, date and machine of its runs (the
``measured`` field ``bench`` writes; "not recorded" for a file without one).

Columns: for each filter, the trials that reached the goal with the plain
nominal and with ``--replan``; the trials ``passthrough`` collided in (its plain run, else
its ``--replan`` one); the
collisions of both filters together; ``sampled_cbf``'s smallest true clearance
(with the scene's margin) and its tick median / p99, plain nominal.

``--detail`` writes the per-run table of docs/benchmarks.md instead: one row per
scene, filter and follower, with the stalled trials (no collision, no goal),
the share of all ticks on the fast path, the median time to goal of the
trials that got there, the seeds that failed and the route shifts of a
replanning follower; ``passthrough`` runs are summed under it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

FILTERS = ("sampled_cbf", "linearized_sdf")
ROBOT_NAMES = {"gen3": "Gen3", "panda": "Panda", "ur5": "UR5"}
HEADER = ["robot", "scene", "`sampled_cbf` reached, nominal / replan",
          "`linearized_sdf` reached, nominal / replan", "`passthrough` collided",
          "collisions, both filters", "`sampled_cbf` min clearance", "tick median / p99"]


DETAIL_HEADER = ["scene", "method", "follower", "success", "collided", "stalled",
                 "min clearance (mm)", "tick median / p99 (ms)", "fast path",
                 "median time to goal (s)", "failed seeds", "route shifts"]


def load_runs(paths: list[Path]) -> list[tuple[Path, dict]]:
    """Every run of every file, with the file it is from.

    Raises:
        ValueError: a file that is not a bench JSON, naming it.
    """
    out = []
    for path in paths:
        data = json.loads(path.read_text(encoding="utf-8"))
        for run in data if isinstance(data, list) else [data]:
            if not (isinstance(run, dict) and {"scene", "method", "trials", "summary"} <= set(run)):
                raise ValueError(f"{path}: not a JSON of cbf-filter bench (no scene, method, "
                                 f"trials and summary)")
            out.append((path, run))
    return out


def _replan(run: dict) -> bool:
    return bool(run.get("follower", {}).get("replan", False))


def _reached(run: dict | None) -> str:
    if run is None:
        return "–"
    return f"{sum(t['success'] for t in run['trials'])}/{len(run['trials'])}"


def _collided(runs: list[dict]) -> int:
    return sum(t["collided"] for r in runs for t in r["trials"])


def rows(runs: list[dict]) -> list[list[str]]:
    """One row per (robot, scene), in the order the runs first name them."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in runs:
        groups.setdefault((run.get("robot_name", ""), run["scene"]), []).append(run)
    table = []
    for (robot, scene), group in groups.items():
        def one(method: str, replan: bool, group: list[dict] = group) -> dict | None:
            found = [r for r in group if r["method"] == method and _replan(r) == replan]
            return found[-1] if found else None  # a later file replaces an earlier one
        cells = [ROBOT_NAMES.get(robot, robot), f"`{scene}`"]
        for m in FILTERS:
            cells.append(f"{_reached(one(m, False))} / {_reached(one(m, True))}")
        passthrough = one("passthrough", False) or one("passthrough", True)  # (they agree)
        cells.append(f"{_collided([passthrough])}/{len(passthrough['trials'])}"
                     if passthrough else "–")
        filtered = [r for r in group if r["method"] in FILTERS]
        cells.append(str(_collided(filtered)) if filtered else "–")
        s = one("sampled_cbf", False)
        if s is None:
            cells += ["–", "–"]
        else:
            margin = s.get("config", {}).get("margin")
            cells.append(f"{1000 * s['summary']['min_clearance_m']:.2f} mm"
                         + (f" (margin {1000 * margin:g})" if margin is not None else ""))
            cells.append(f"{s['summary']['tick_ms_median']:.2f} / "
                         f"{s['summary']['tick_ms_p99']:.1f} ms")
        table.append(cells)
    return table


def detail_row(run: dict) -> list[str]:
    """One run (a scene, a filter, a follower) as a row of :data:`DETAIL_HEADER`."""
    trials, s, replan = run["trials"], run["summary"], _replan(run)
    ok = [t for t in trials if t["success"]]
    failed = [str(t["seed"]) for t in trials if not t["success"]]
    ticks = sum(t.get("ticks", 0) for t in trials)
    fast = sum(t.get("fast_path_share", 0.0) * t.get("ticks", 0) for t in trials) / max(ticks, 1)
    times = [t["time_to_goal_s"] for t in ok if t.get("time_to_goal_s") is not None]
    goal = statistics.median(times) if times else None
    return [f"`{run['scene']}`", run["method"], "replan" if replan else "IV-B",
            f"{len(ok)}/{len(trials)}", f"{_collided([run])}/{len(trials)}",
            str(sum(not t["success"] and not t["collided"] for t in trials)),
            f"{1000 * s['min_clearance_m']:.2f}",
            f"{s['tick_ms_median']:.2f} / {s['tick_ms_p99']:.1f}", f"{100 * fast:.0f} %",
            f"{goal:.1f}" if goal is not None else "–", ", ".join(failed) or "—",
            str(sum(t.get("replans", 0) for t in trials)) if replan else "—"]


def detail(runs: list[dict]) -> tuple[list[list[str]], str]:
    """The filters' rows, by scene then follower, and a line on ``passthrough``."""
    order = {scene: i for i, scene in enumerate(dict.fromkeys(r["scene"] for r in runs))}
    filtered = sorted((r for r in runs if r["method"] in FILTERS),
                      key=lambda r: (order[r["scene"]], _replan(r)))
    through = [r for r in runs if r["method"] == "passthrough" and not _replan(r)]
    line = "; ".join(f"`{r['scene']}` {_collided([r])}/{len(r['trials'])} "
                     f"(down to {1000 * r['summary']['min_clearance_m']:.1f} mm)" for r in through)
    return [detail_row(r) for r in filtered], (f"`passthrough` collided in {line}." if line else "")


def sources(runs: list[tuple[Path, dict]]) -> str:
    """Where the figures come from: per commit and machine, the files, the
    span of their dates and of the machine's load average."""
    groups: dict[tuple[str, str], dict] = {}
    for path, run in runs:
        m = run.get("measured")
        key = (m["commit"], m["machine"]) if m else ("", "")
        g = groups.setdefault(key, {"files": [], "dates": [], "loads": []})
        if path.name not in g["files"]:
            g["files"].append(path.name)
        if m:
            g["dates"].append(m["date"])
            g["loads"].append(float(m["load"]))
    out = []
    for (commit, machine), g in groups.items():
        files = ", ".join(f"`{f}`" for f in g["files"])
        if not commit:
            out.append(f"{files}: commit, date and machine not recorded")
            continue
        out.append(f"{files} at `{commit}`, {_span(g['dates'], str)}, {machine}, load average "
                   f"{_span(g['loads'], lambda x: f'{x:.1f}')}")
    return "; ".join(out)


def _span(xs: list, fmt) -> str:
    """``min–max`` of ``xs`` as ``fmt`` writes them (one value when they agree)."""
    lo, hi = min(xs), max(xs)
    return fmt(lo) if lo == hi else f"{fmt(lo)}–{fmt(hi)}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cbf-filter bench-table", description=__doc__.split("\n\n")[0])
    p.add_argument("json", nargs="+", type=Path, help="files written by cbf-filter bench --json")
    p.add_argument("--write", type=Path, default=None, metavar="FILE.md",
                   help="replace the block --block of FILE.md with the table")
    p.add_argument("--block", default=None,
                   help="the block's name (default results, with --detail gen3 scenes)")
    p.add_argument("--detail", action="store_true",
                   help="one row per scene, filter and follower (docs/benchmarks.md's table)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    a = build_parser().parse_args(argv)
    runs = load_runs(a.json)
    from .doc_block import markdown_table, rerun_command, stamp, write_block
    extra = ""
    if a.detail:
        body, extra = detail([r for _, r in runs])
        table = markdown_table(DETAIL_HEADER, body)
    else:
        table = markdown_table(HEADER, rows([r for _, r in runs]))
    print(table + (f"\n\n{extra}" if extra else ""))
    if a.write:
        repo = Path(__file__).resolve().parents[3]
        note = (stamp(repo, rerun_command("cbf-filter bench-table", argv))
                + f". Figures: {sources(runs)}." + (f" {extra}" if extra else ""))
        block = a.block or ("gen3 scenes" if a.detail else "results")
        write_block(a.write, block, table + "\n\n" + note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
