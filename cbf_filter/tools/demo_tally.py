"""What several demo runs add up to: the tally line ``demo --runs R`` prints,
and the same as a table row that ``demo --write FILE.md`` puts into a page's
measured block (stamped with the command, commit and machine)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

HEADER = ["runs", "route", "--load", "collisions", "reached the goal", "min true clearance (mm)",
          "worst tick p99 (ms)", "deadline ticks", "overruns", "ticks", "runs with an error"]


def tally(results: Sequence, load: int, route: str) -> str:
    """One line over several runs (``DemoResult``): :func:`tally_row`'s
    figures, as ``demo --runs`` prints them."""
    n, _, _, coll, goal, worst, p99, dead, over, _, errs = tally_row(results, load, route)
    return (f'{n} runs (--load {load}, route {route}): {coll} collisions, {goal} reached the '
            f'goal, min true clearance {worst} mm, worst tick p99 {p99} ms, deadline ticks '
            f'{dead}, overruns {over}, runs with an error {errs}')


def tally_row(results: Sequence, load: int, route: str) -> list[str]:
    """The tally as a row of :data:`HEADER`: collisions, goals, the smallest
    clearance, the worst tick p99, deadline answers, overruns, ticks, errors."""
    return [str(len(results)), route, str(load), str(sum(r.collided for r in results)),
            str(sum(r.goal_reached for r in results)),
            f'{min(r.min_clearance_mm for r in results):.2f}',
            f'{max(r.tick_p99_ms for r in results):.1f}',
            str(sum(r.deadlines for r in results)), str(sum(r.overruns for r in results)),
            str(sum(r.ticks for r in results)), _errors(results)]


def _errors(results: Sequence) -> str:
    """How many runs reported an error (an unclean shutdown, a process that
    failed), with the distinct errors: the table must not hide them."""
    errs = [r.error for r in results if r.error]
    return f"{len(errs)}" + (f" ({'; '.join(sorted(set(errs)))})" if errs else "")


def write_tally(path: str, block: str, results: Sequence, load: int, route: str,
                argv: list[str]) -> None:
    """The tally's table into ``path``'s measured block ``block``."""
    from cbf_filter.tools.bench.doc_block import markdown_table, write_measured
    write_measured(Path(path), block, markdown_table(HEADER, [tally_row(results, load, route)]),
                   'cbf-filter demo', argv)
