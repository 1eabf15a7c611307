"""Run a sweep into its results file: resume, engines, progress, summary.

The driver expands the spec into trial keys, drops those whose row the
results file already holds (a resumed sweep runs only the missing keys),
hands the rest to an engine and appends each row as it arrives, with a tqdm
bar (trials done, rate, ETA; successes, collisions, retries).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from . import engines
from .spec import Sweep, key_id
from .store import ResultsFile, latest, read_rows


@dataclass
class SweepRun:
    """What one invocation did."""

    total: int  # trials of the spec
    skipped: int  # already in the results file
    ran: int  # rows written by this run
    wall_s: float
    stats: engines.RunStats
    engine: str
    workers: int
    interrupted: bool = False


def spec_rows(sweep: Sweep, path: str | Path) -> list[dict]:
    """The results file's rows of this spec's trials, in the spec's order."""
    have = latest(read_rows(path))
    return [have[i] for i in (key_id(k) for k in sweep.trials()) if i in have]


def run_sweep(sweep: Sweep, out: str | Path, engine: str = "local", workers: int = 1,
              address: str | None = None, progress: bool = True, max_retries: int = 2,
              log=print) -> SweepRun:
    """Run the trials of ``sweep`` that ``out`` lacks, appending their rows.

    Args:
        sweep: the parsed spec.
        out: JSON Lines results file (created, or resumed).
        engine: ``local`` (``workers`` processes; 1 = this process) or ``ray``.
        workers: local processes, or the CPUs of a local Ray instance.
        address: an existing Ray cluster (``engine='ray'``).
        progress: show a tqdm bar.
        max_retries: resubmissions of a trial whose worker died.
        log: where the one-line messages go.
    Returns:
        :class:`SweepRun`; a Ctrl-C returns with ``interrupted`` set, the
        file holding every row finished before it."""
    keys = sweep.trials()
    have = latest(read_rows(out))
    done = {i for i, r in have.items() if "error" not in r}
    todo = [k for k in keys if key_id(k) not in done]
    parallel = engine == "ray" or workers > 1
    where = (f"Ray at {address}" if engine == "ray" and address else
             f"local Ray, {workers} CPUs" if engine == "ray" else
             f"{workers} local workers" if workers > 1 else "this process")
    log(f"sweep {sweep.name}: {len(keys)} trials, {len(keys) - len(todo)} already in {out}, "
        f"running {len(todo)} on {where}")
    bar = _bar(len(todo), sweep.name, progress)
    counts = {"ok": 0, "coll": 0, "retries": 0}
    ran = [0]

    def on_row(row: dict) -> None:
        row.update(engine=engine, workers=workers, under_load=parallel)
        writer.add(row)
        ran[0] += 1
        if "error" not in row:
            counts["ok"] += bool(row["result"]["success"])
            counts["coll"] += bool(row["result"]["collided"])
        bar.update(1)
        bar.set_postfix(counts, refresh=False)

    def on_retry(kid: str, attempt: int) -> None:
        counts["retries"] += 1
        log(f"sweep: a worker died; trial {kid} resubmitted (attempt {attempt})")

    t0 = time.perf_counter()
    stats, interrupted = engines.RunStats(), False
    with ResultsFile(out) as writer:
        try:
            if engine == "ray":
                stats = engines.run_ray(todo, on_row, workers, address, max_retries)
            elif workers > 1:
                stats = engines.run_local(todo, on_row, workers, max_retries, on_retry)
            else:
                stats = engines.run_inline(todo, on_row)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
    return SweepRun(len(keys), len(keys) - len(todo), ran[0], time.perf_counter() - t0, stats,
                    engine, workers, interrupted)


def _bar(total: int, name: str, progress: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=f"sweep {name}", unit="trial", disable=not progress,
                file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
