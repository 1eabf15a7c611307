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
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

FILTERS = ("sampled_cbf", "linearized_sdf")
ROBOT_NAMES = {"gen3": "Gen3", "panda": "Panda", "ur5": "UR5"}
HEADER = ["robot", "scene", "`sampled_cbf` reached, nominal / replan",
          "`linearized_sdf` reached, nominal / replan", "`passthrough` collided",
          "collisions, both filters", "`sampled_cbf` min clearance", "tick median / p99"]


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


def sources(runs: list[tuple[Path, dict]]) -> str:
    """Where the figures come from: each file's commit, date and machine."""
    by_file: dict[str, set[str]] = {}
    for path, run in runs:
        m = run.get("measured")
        where = (f"`{m['commit']}`, {m['date']}, {m['machine']}, load average {m['load']}"
                 if m else "commit, date and machine not recorded")
        by_file.setdefault(path.name, set()).add(where)
    return "; ".join(f"`{name}` at {' and '.join(sorted(w))}" for name, w in by_file.items())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cbf-filter bench-table", description=__doc__.split("\n\n")[0])
    p.add_argument("json", nargs="+", type=Path, help="files written by cbf-filter bench --json")
    p.add_argument("--write", type=Path, default=None, metavar="FILE.md",
                   help="replace the block --block of FILE.md with the table")
    p.add_argument("--block", default="results", help="the block's name (default results)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    a = build_parser().parse_args(argv)
    runs = load_runs(a.json)
    from .doc_block import markdown_table, stamp, write_block
    table = markdown_table(HEADER, rows([r for _, r in runs]))
    print(table)
    if a.write:
        repo = Path(__file__).resolve().parents[3]
        note = (stamp(repo, "cbf-filter bench-table " + shlex.join(argv))
                + f". Figures: {sources(runs)}.")
        write_block(a.write, a.block, table + "\n\n" + note)
    return 0


if __name__ == "__main__":
    sys.exit(main())
