"""Parameter sweeps and per-arm tuning on all cores or a Ray cluster.

``cbf-filter sweep SPEC.yaml`` runs every trial of a spec (:mod:`.spec`)
through the benchmark's own trial function (:mod:`.trial`), on local
worker processes or Ray (:mod:`.engines`), into a JSON Lines results file
that survives interruption and resumes (:mod:`.store`), and writes the
per-group table and Pareto plot (:mod:`.summary`)::

    sweep SPEC.yaml [--out R.jsonl] [--engine local|ray] [--workers N] [--address ADDR]
          [--baseline] [--compare OTHER.jsonl] [--max-retries K] [--no-progress]

``cbf-filter tune SPEC.yaml --out PARAMS.yaml [--budget-ms MS]`` runs the
same sweep and writes the chosen parameter set for ``filter_node``
(:mod:`.tune`).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # the workers inherit it: one BLAS thread each

import argparse
import shlex
import sys
from pathlib import Path

from . import engines
from .run import SweepRun, run_sweep, spec_rows
from .spec import SpecError, load_spec
from .summary import compare, format_table, groups, plot_pareto

__all__ = ["main_sweep", "main_tune", "run_sweep", "load_spec"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", metavar="SPEC.yaml", help="the sweep specification")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local worker processes (default) or Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="local processes, or CPUs of a local Ray instance (default: all cores; "
                        "1 = sequentially in this process)")
    p.add_argument("--address", default=None,
                   help="--engine ray: an existing cluster (default: start a local instance)")
    p.add_argument("--max-retries", type=int, default=2,
                   help="resubmissions of a trial whose worker died (default 2)")
    p.add_argument("--no-progress", action="store_true")


def sweep_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cbf-filter sweep", description=__doc__.split("\n\n")[0])
    _common(p)
    p.add_argument("--out", default=None, metavar="R.jsonl",
                   help="results file (default: the spec's name + .jsonl in the current folder); "
                        "an existing file is resumed; R.md and R.png get the summary")
    p.add_argument("--baseline", action="store_true",
                   help="first run the same trials sequentially in this process (into "
                        "R.sequential.jsonl), then the sweep, both from scratch, and print the "
                        "speed-up and the per-trial comparison")
    p.add_argument("--compare", default=None, metavar="OTHER.jsonl",
                   help="after the sweep, check the per-trial results against another results "
                        "file (exit 1 if any differ)")
    return p


def _workers(args) -> int:
    w = args.workers if args.workers is not None else engines.default_workers()
    if w < 1:
        raise SpecError(f"--workers must be >= 1, got {w}")
    return w


def _report(run: SweepRun, out: Path) -> None:
    s = run.stats
    retry = (f", worker deaths: {s.pool_restarts} (pool restarted), trials resubmitted: "
             f"{s.retries}, given up: {len(s.given_up)}" if s.pool_restarts else "")
    print(f"sweep: {run.ran} trials in {run.wall_s:.1f} s on {run.engine} "
          f"({run.workers} worker{'s' if run.workers != 1 else ''}), "
          f"{run.skipped} resumed from {out}{retry}")
    if run.interrupted:
        print(f"sweep: interrupted; {out} holds every finished trial; run the same command "
              "again to resume", file=sys.stderr)


def summarize(sweep, out: Path, title: str = "") -> str:
    """Table (printed and written to R.md) and Pareto plot (R.png) of the spec's rows."""
    rows = spec_rows(sweep, out)
    gs = groups(rows)
    note = ", up to {} workers".format(max((r.get("workers", 1) for r in rows), default=1))
    table = format_table(gs, note)
    out.with_suffix(".md").write_text(f"# sweep {sweep.name}\n\n{title}\n\n{table}\n")
    plot_pareto(gs, str(out.with_suffix(".png")), f"sweep {sweep.name}: success vs tick p99")
    return table


def _cores(rows: list[dict], wall_s: float) -> float:
    """Trial CPU seconds per wall second: the cores a pass actually had."""
    return sum(r.get("cpu_s", 0.0) for r in rows) / wall_s if wall_s > 0 else float("nan")


def _baseline(sweep, out: Path, args, workers: int) -> int:
    seq = out.with_name(out.stem + ".sequential.jsonl")
    for p in (seq, out):
        p.unlink(missing_ok=True)
    a = run_sweep(sweep, seq, "local", 1, progress=not args.no_progress)
    b = run_sweep(sweep, out, args.engine, workers, args.address, not args.no_progress,
                  args.max_retries)
    _report(b, out)
    if a.interrupted or b.interrupted:
        return 130
    rows_a, rows_b = spec_rows(sweep, seq), spec_rows(sweep, out)
    n, diff = compare(rows_a, rows_b)
    print(f"sweep: sequential {a.wall_s:.1f} s, {args.engine} x{workers} {b.wall_s:.1f} s: "
          f"speed-up {a.wall_s / b.wall_s:.2f}x ({n} trials; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores at the end)")
    print(f"sweep: cores the trials got (trial CPU time / wall time): sequential "
          f"{_cores(rows_a, a.wall_s):.2f}, {args.engine} x{workers} {_cores(rows_b, b.wall_s):.2f}")
    print(f"sweep: per-trial success/collision/clearance/ticks: "
          f"{'identical' if not diff else f'{len(diff)} differ'} ({n - len(diff)}/{n})")
    return 1 if diff else 0


def main_sweep(argv: list[str] | None = None) -> int:
    """``cbf-filter sweep``; exit 0, 1 (a --compare difference), 2 (bad input), 130 (Ctrl-C)."""
    args = sweep_parser().parse_args(sys.argv[1:] if argv is None else argv)
    sweep = load_spec(args.spec)
    workers = _workers(args)
    out = Path(args.out or f"{sweep.name}.jsonl")
    if args.baseline:
        rc = _baseline(sweep, out, args, workers)
    else:
        run = run_sweep(sweep, out, args.engine, workers, args.address, not args.no_progress,
                        args.max_retries)
        _report(run, out)
        rc = 130 if run.interrupted else 0
    if rc == 130:
        return rc
    print(summarize(sweep, out, f"Command: `cbf-filter sweep {shlex.join(argv or sys.argv[1:])}`"))
    if args.compare:
        n, diff = compare(spec_rows(sweep, out), spec_rows(sweep, args.compare))
        print(f"sweep: against {args.compare}: {n} common trials, "
              f"{'identical' if not diff else f'{len(diff)} differ: ' + ', '.join(diff[:5])}")
        return 1 if diff or not n else 0
    return 0


def main_tune(argv: list[str] | None = None) -> int:
    """``cbf-filter tune``: sweep, choose, write the params file and its evidence."""
    from .tune import check_closed_loop, write_tuned

    p = argparse.ArgumentParser(prog="cbf-filter tune", description=(
        "The parameter set with no collision and the most successes within a tick budget, "
        "over the spec's scenes (one arm), as a filter_node params file."))
    _common(p)
    p.add_argument("--out", required=True, metavar="PARAMS.yaml",
                   help="params file to write; PARAMS.md gets the evidence, PARAMS.png the "
                        "Pareto plot, PARAMS.jsonl the trials (resumed when present)")
    p.add_argument("--budget-ms", type=float, default=None,
                   help="tick p99 budget (ms; default: the tick period 1000/rate_hz)")
    p.add_argument("--timing-trials", type=int, default=2, metavar="K",
                   help="judge the budget on K trials per scene rerun one after another in this "
                        "process, not on the parallel sweep's tick times (default 2; 0 = the "
                        "sweep's)")
    p.add_argument("--check", action="store_true",
                   help="then run the closed loop (the demo's three nodes) on every scene with "
                        "the written parameters; exit 1 unless each reaches its goal without "
                        "collision")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    sweep = load_spec(args.spec)
    out = Path(args.out)
    results = out.with_suffix(".jsonl")
    run = run_sweep(sweep, results, args.engine, _workers(args), args.address,
                    not args.no_progress, args.max_retries)
    _report(run, results)
    if run.interrupted:
        return 130
    command = "cbf-filter tune " + shlex.join(sys.argv[1:] if argv is None else argv)
    rc = write_tuned(sweep, spec_rows(sweep, results), out, args.budget_ms, command,
                     args.timing_trials)
    if rc == 0 and args.check:
        rc = check_closed_loop(sweep, out)
    return rc
